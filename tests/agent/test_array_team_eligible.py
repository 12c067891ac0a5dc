"""Which processes step their agents as one array team (agent.array_team.array_team_eligible): plain bearing-law
agents on one vehicle batch; anything that needs an agent's own path keeps it."""

from types import SimpleNamespace

import pytest

from agent.array_team import array_team_eligible
from agent.control_stage import ControlStage
from agent.links.sim_batch import BatchedGeometricSensing, BatchedSimVehicle
from agent.shares import BatchShares
from transport.faults import FaultLayer, Impairment
from tests.agent.conftest import agent_config

SHARES = object.__new__(BatchShares)


def _agent(i: int, batch: object, **fields) -> SimpleNamespace:
    cfg = agent_config(i, 4, **fields)
    vehicle = object.__new__(BatchedSimVehicle)
    vehicle._batch = batch
    return SimpleNamespace(config=cfg, stage=ControlStage(cfg), vehicle=vehicle,
                           sensing=object.__new__(BatchedGeometricSensing),
                           faults=FaultLayer(i, cfg.impairment, dict(cfg.link_impairments), cfg.seed))


@pytest.mark.parametrize("lockstep", [True, False])
def test_plain_agents_of_one_batch_step_as_arrays(lockstep):
    batch = object()
    agents = [_agent(i, batch, lockstep=lockstep) for i in range(4)]
    assert array_team_eligible(agents, SHARES, lockstep=lockstep) is True
    assert array_team_eligible(agents, SHARES, lockstep=not lockstep) is False  # the other clock's team


@pytest.mark.parametrize("fields", [{"impairment": Impairment(loss=0.1)}, {"leader_velocity_mps": (0.2, 0.0, 0.0)},
                                    {"array_ticks": False}, {"law": "bearing_distance"}, {"max_speed_mps": 0.5},
                                    {"rate_hz": 10.0}, {"takeoff_altitude_m": 1.0}, {"safety": "cbf"}])
def test_one_agent_that_needs_its_own_path_keeps_the_whole_process_on_it(fields):
    batch = object()
    agents = [_agent(i, batch, lockstep=True) for i in range(3)] + [_agent(3, batch, lockstep=True, **fields)]
    assert array_team_eligible(agents, SHARES, lockstep=True) is False


def test_agents_on_two_vehicle_batches_or_alone_keep_their_own_paths():
    agents = [_agent(i, object(), lockstep=True) for i in range(2)]
    assert array_team_eligible(agents, SHARES, lockstep=True) is False
    assert array_team_eligible(agents[:1], SHARES, lockstep=True) is False
    batch = object()
    assert array_team_eligible([_agent(i, batch, lockstep=True) for i in range(2)], object(), lockstep=True) is False
