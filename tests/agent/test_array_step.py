"""The array team's step (agent.array_step) against each agent's own path: the links' checks and the world-frame
bearings, the neighbours' bearings back from their shares, Tron eq. 20 with the speed limit, the failsafes' reasons."""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from agent.algorithm import Measurement, Observation, Share
from agent.array_step import EdgeTable, failsafes, law_velocities, measurements
from agent.control_stage import ControlStage
from agent.links.readings import VehicleReading
from agent.links.receive_checks import rotation_from_wxyz
from agent.links.sim import sense_reading
from agent.neighbours import NeighbourTable
from transport.messages import RejectedMessage, RelativeMeasurement, SenseMsg, SharedBearing, ShareMsg
from tests.agent.conftest import agent_config

COUNT = 9


def _agents(rng: np.random.Generator, dimension: int = 3, **fields) -> list:
    """COUNT agents, each with 4 random neighbours, as the team reads them (config, stage, table)."""
    out = []
    for i in range(COUNT):
        others = [j for j in range(COUNT) if j != i]
        neighbours = tuple(sorted(rng.choice(others, 4, replace=False).tolist()))
        cfg = agent_config(i, COUNT, lockstep=True, dimension=dimension, neighbours=neighbours, **fields)
        out.append(SimpleNamespace(config=cfg, stage=ControlStage(cfg), table=NeighbourTable(neighbours)))
    return out


def _unit(rng, scale: float = 1.0) -> tuple:
    b = rng.normal(size=3)
    return tuple((scale * b / np.linalg.norm(b)).tolist())


def _senses(rng, agents) -> list[SenseMsg]:
    """Each agent's measurements of its neighbours and one more robot, some bearings a little off unit length."""
    msgs = []
    for a in agents:
        i = a.config.agent_id
        seen = list(a.table.ids) + [next(j for j in range(COUNT) if j != i and j not in a.table.ids)]
        rows = [RelativeMeasurement(neighbour=j, bearing_body=_unit(rng, rng.choice([1.0, 0.93, 1.08])),
                                    range_m=float(rng.uniform(1, 5))) for j in rng.permutation(seen).tolist()]
        msgs.append(SenseMsg(agent=i, step=3, time_s=0.15, measurements=rows))
    return msgs


def _rotation(rng) -> tuple:
    q = rng.normal(size=4)
    return tuple((q / np.linalg.norm(q)).tolist())


def test_measurements_are_what_each_agents_link_and_stage_make_of_them():
    """Checked and normalised as sense_reading does, rotated as ControlStage.bearings_world does: the same floats."""
    rng = np.random.default_rng(7)
    agents = _agents(rng)
    msgs = _senses(rng, agents)
    quaternions = [_rotation(rng) for _ in agents]
    rotations = [tuple(rotation_from_wxyz(q).ravel().tolist()) for q in quaternions]
    counts, neighbours, _, world = measurements(msgs, rotations, COUNT)
    start = 0
    for a, msg, q in zip(agents, msgs, quaternions):
        reading = sense_reading(0.0, msg, COUNT)
        state = VehicleReading(3, 0.15, (0, 0, 0), (0, 0, 0), rotation_from_wxyz(q), True, False, False)
        own = a.stage.bearings_world(state, reading)
        mine = [tuple(row) for row in world[start:start + len(own)].tolist()]
        assert mine == own  # bit for bit
        assert neighbours[start:start + len(own)].tolist() == [m.neighbour for m in reading.measurements]
        start += len(own)
    assert counts == [len(m.measurements) for m in msgs] and start == len(world)


def test_a_measurement_a_link_rejects_leaves_the_step_to_each_agents_path():
    rng = np.random.default_rng(8)
    agents = _agents(rng)
    msgs = _senses(rng, agents)
    msgs[4].measurements[1].bearing_body = (2.0, 0.0, 0.0)  # norm 2: refused by the link
    with pytest.raises(RejectedMessage):
        sense_reading(0.0, msgs[4], COUNT)
    assert measurements(msgs, [tuple(np.eye(3).ravel())] * COUNT, COUNT) is None


@pytest.mark.parametrize("dimension, gain, max_speed_mps", [(3, 1.0, 1.0), (2, 4.0, 0.3)])
def test_the_law_on_arrays_commands_what_each_agents_stage_commands(dimension, gain, max_speed_mps):
    """Eq. 20 and the limit on the edges' arrays, each neighbour's bearing back from its share (its first row for
    me; none, or a share without me: NaN), equal to ControlStage.command on each agent's observation."""
    rng = np.random.default_rng(dimension)
    agents = _agents(rng, dimension, gain=gain, max_speed_mps=max_speed_mps)
    msgs = _senses(rng, agents)
    rotations = [tuple(np.eye(3).ravel())] * COUNT
    counts, neighbours, _, world = measurements(msgs, rotations, COUNT)
    shares = {}
    for j in range(COUNT - 1):  # the last agent shares nothing
        rows = [SharedBearing(neighbour=int(k), bearing_world=_unit(rng)) for k in rng.choice(COUNT, 6).tolist()
                if rng.random() < 0.8]  # repeats: the first row for a neighbour counts
        shares[j] = ShareMsg(agent=j, step=2, seq=2, time_s=0.1, bearings=rows)
    edges = EdgeTable(agents, COUNT)
    mutual = edges.with_shares(shares, {})
    owners = np.repeat(np.arange(COUNT), counts)
    at, graph = edges.find(np.asarray([a.config.agent_id for a in agents])[owners] * (COUNT + 1) + neighbours)
    reasons = [""] * COUNT
    limited, failed = law_velocities(owners[graph], COUNT, world[graph], edges.desired[at[graph]],
                                     mutual[at[graph]], gain, dimension == 2, max_speed_mps, reasons, "BearingLaw")
    assert failed == [] and reasons == [""] * COUNT
    start = 0
    for r, (a, msg) in enumerate(zip(agents, msgs)):
        reading = sense_reading(0.0, msg, COUNT)
        rows = world[start:start + counts[r]].tolist()
        start += counts[r]
        measured = tuple(Measurement(m.neighbour, tuple(b), m.range_m) for m, b in zip(reading.measurements, rows)
                         if m.neighbour in a.table.ids)
        seen = {j: Share({}, 0.0, shares[j].bearings, 0.1) for j in a.table.ids if j in shares}
        obs = Observation(0.15, 3, (0, 0, 0), (0, 0, 0), np.eye(3), measured, seen)
        reference = a.stage.command(obs, list(a.table.ids))
        assert reference.hold is False
        assert np.array_equal(limited[r], reference.velocity_world_mps)  # bit for bit
    assert max(np.linalg.norm(limited, axis=1)) == pytest.approx(max_speed_mps)  # the limit acted


def test_failsafes_hold_with_each_agents_reasons_in_its_order():
    """A stale neighbour (its share older than staleness_s) before no neighbour measured; an earlier hold stays."""
    nbr = np.array([[1, 2, 9], [0, 2, 9], [0, 1, 9], [1, 2, 9]])  # 9: padding, never stale
    age = np.array([[0.2, 1.5, -math.inf], [0.1, 0.1, -math.inf], [3.0, 2.0, -math.inf], [2.0, 0.0, -math.inf]])
    reasons = ["", "", "", "vehicle link lost"]
    failsafes(reasons, nbr, [0, 1, 2, 3], age, 1.0, np.array([2, 0, 2, 2]))
    table = NeighbourTable((0, 1))
    table.entries[0].received_s, table.entries[1].received_s = 7.0, 8.0
    assert reasons[2] == f"stale neighbours {table.stale(10.0, 1.0)}" == "stale neighbours [0, 1]"
    assert reasons == ["stale neighbours [2]", "no live neighbour measured", "stale neighbours [0, 1]",
                       "vehicle link lost"]
