"""What a scenario's proximity sensing becomes in the run's plan: the world measures it when the barrier (or a plug-in
that may read it) acts on it, and not for laws that never look at it; what the barrier needs is checked up front."""

import pytest

from deploy.run.plan import barrier_reach_m, make_plan
from deploy.scenario import ScenarioError, load_scenario
from tests.deploy.conftest import SCENARIOS
from transport.session import SessionConfig


def _world(name, **overrides):
    return make_plan(load_scenario(SCENARIOS / name, overrides), SessionConfig()).world


def test_the_world_measures_proximity_when_something_acts_on_it():
    assert _world("crossing.toml").proximity_radius_m == 3.0  # safety cbf
    assert _world("flocking10.toml", **{"sensing.proximity_radius_m": 2.5}).proximity_radius_m == 2.5
    assert _world("bearing7.toml").proximity_radius_m == 0.0  # the bearing law alone never reads it
    assert _world("bearing7.toml", **{"estimation.plugins": ["x:Y"]}).proximity_radius_m == 3.0  # a plug-in may


def test_the_radius_must_reach_where_the_barrier_acts():
    # v |p| = k_c (|p|^2 - D_c^2) at the reach: the barrier row binds there at full speed
    reach = barrier_reach_m(1.0, 1.0, 0.5)
    assert 1.0 * reach == pytest.approx(1.0 * (reach ** 2 - 0.25))
    with pytest.raises(ScenarioError, match=r"sensing.proximity_radius_m >= 1.21 m"):
        _world("crossing.toml", **{"sensing.proximity_radius_m": 1.2})
    assert _world("crossing.toml", **{"sensing.proximity_radius_m": 1.21}).proximity_radius_m == 1.21


def test_check_says_whom_the_barrier_acts_on():
    from deploy.check import check_scenario

    lines = []
    check_scenario(load_scenario(SCENARIOS / "crossing.toml", {}), echo=lines.append)
    assert "safety: D_c 0.5 m on every robot within 3 m (proximity sensing; the barrier acts from 1.21 m at 1 m/s)" \
        in lines
    lines.clear()
    check_scenario(load_scenario(SCENARIOS / "bearing7.toml", {}), echo=lines.append)
    assert not [line for line in lines if line.startswith("safety")]
