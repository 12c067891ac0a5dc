"""The batch form of the bearing law (one call for a process's agents) against each agent's own law and limit."""

import math

import numpy as np
import pytest

from agent.algorithm import Law, Measurement, Observation, Share
from agent.control_stage import ControlStage
from agent.laws_batch import batch_commands
from tests.agent.conftest import agent_config


class Drift(Law):
    """A user plug-in (named by the test below as module:Class)."""

    def velocity(self, obs):
        return (0.1, 0.0, 0.0)


class _Row:
    """A shared bearing row as a ShareMsg's SharedBearing carries it."""

    def __init__(self, neighbour: int, bearing_world) -> None:
        self.neighbour, self.bearing_world, self.range_m = neighbour, bearing_world, math.nan


def _observation(rng: np.random.Generator, agent: int, count: int) -> Observation:
    """Agent `agent`'s noisy bearings to every other agent, and their shares (some without a bearing to it)."""
    measurements, shares = [], {}
    for j in range(count):
        if j == agent:
            continue
        b = rng.normal(size=3)
        measurements.append(Measurement(j, tuple((b / np.linalg.norm(b)).tolist()), math.nan))
        back = [] if rng.random() < 0.25 else [_Row(agent, tuple(rng.normal(size=3).tolist()))]
        shares[j] = Share({}, 0.0, back)
    return Observation(1.0, 20, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.eye(3), tuple(measurements), shares)


@pytest.mark.parametrize("dimension, gain, max_speed_mps", [(3, 1.0, 1.0), (2, 4.0, 0.3)])
def test_batch_commands_are_each_agents_own_law_and_speed_limit(dimension, gain, max_speed_mps):
    rng = np.random.default_rng(dimension)
    count = 9
    stages = [ControlStage(agent_config(i, count, lockstep=True, dimension=dimension, gain=gain,
                                        max_speed_mps=max_speed_mps)) for i in range(count)]
    assert all(s.batch_law is s.law for s in stages)
    observations = [_observation(rng, i, count) for i in range(count)]
    batched = batch_commands(stages, observations)
    for stage, obs, command in zip(stages, observations, batched):
        reference = stage.command(obs, list(obs.shares))  # the per-agent path: BearingLaw.velocity, saturate_speed
        assert command.hold is False and reference.hold is False
        assert np.array_equal(command.velocity_world_mps, reference.velocity_world_mps)
    speeds = [np.linalg.norm(c.velocity_world_mps) for c in batched]
    assert max(speeds) == pytest.approx(max_speed_mps)  # some agents were limited (the test sees the limit work)


def test_laws_without_a_batch_form_keep_the_per_agent_path():
    """A bearing+distance law, a safety filter, a user plug-in: no batch law, so the agent asks its own stage."""
    assert ControlStage(agent_config(0, 3, law="bearing_distance")).batch_law is None
    assert ControlStage(agent_config(0, 3, safety="cbf")).batch_law is None
    assert ControlStage(agent_config(0, 3, law="tests.agent.test_laws_batch:Drift")).batch_law is None
    stage = ControlStage(agent_config(0, 3, law="bearing_distance"))
    with pytest.raises(ValueError, match="no batch form"):
        batch_commands([stage], [_observation(np.random.default_rng(0), 0, 3)])


def test_the_batch_reads_a_neighbours_first_bearing_to_me_from_rows_every_reader_shares():
    """Each neighbour's rows are one list that all its followers read (as a decoded share's are), holding a bearing
    to several agents and, here, two to agent 0: the batch takes the first, as BearingLaw.mutual_bearings does;
    control: the rows with the two swapped give agent 0 another command."""
    count = 4
    stages = [ControlStage(agent_config(i, count, lockstep=True, dimension=3, gain=1.0, max_speed_mps=50.0))
              for i in range(count)]
    rng = np.random.default_rng(7)

    def unit():
        b = rng.normal(size=3)
        return tuple((b / np.linalg.norm(b)).tolist())
    rows = {j: [_Row(i, unit()) for i in range(count) if i != j] for j in range(count)}
    rows[1].append(_Row(0, unit()))  # a second bearing to agent 0, after the first

    def observations(rows):
        return [Observation(1.0, 20, (0.0,) * 3, (0.0,) * 3, np.eye(3),
                            tuple(Measurement(j, unit(), math.nan) for j in range(count) if j != i),
                            {j: Share({}, 0.0, rows[j]) for j in range(count) if j != i}) for i in range(count)]
    rng_state = rng.bit_generator.state
    obs = observations(rows)
    batched = batch_commands(stages, obs)
    for stage, o, command in zip(stages, obs, batched):
        assert np.array_equal(command.velocity_world_mps, stage.command(o, list(o.shares)).velocity_world_mps)
    swapped = dict(rows)
    swapped[1] = [rows[1][-1], *rows[1][1:-1], rows[1][0]]  # agent 0's two bearings from 1 swapped
    rng.bit_generator.state = rng_state  # the same measurements
    other = batch_commands(stages, observations(swapped))
    assert not np.array_equal(other[0].velocity_world_mps, batched[0].velocity_world_mps)
