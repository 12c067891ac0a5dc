"""Safety live (issues 14 and 30): the zeroing-CBF safety filter around the bearing law, the poster's flocking QP from a
random start, on the complete graph and on knn graphs whose robots meet robots that are not their neighbours, and
flocking after a tracked target, each read at the physics rate from the world's truth. The control experiments: the
same runs without the safety filter, or with the barrier blind to proximity sensing (rows on the graph alone)."""

import pytest

from tests.deploy.conftest import ROOT, summary, zenflock
from tests.deploy.mcap_schemas import assert_log_validates

pytestmark = pytest.mark.processes

TOLERANCE_M = 0.02  # the bound: no pair closer than D_c - 0.02 m


# A plug-in estimator (agent.algorithm's contract) that empties the proximity list before the law and the filter:
# the barrier then has the measured graph neighbours' rows only, as before issue 30
GRAPH_ONLY = '''
from agent.algorithm import Estimator


class GraphOnlyBarrier(Estimator):
    def estimate(self, obs):
        return obs.replace(nearby=())
'''


def _run(tmp_path, scenario, name, *overrides, env=None):
    out = tmp_path / name
    args = [a for o in overrides for a in ("--set", o)]
    done = zenflock("run", str(ROOT / "scenarios" / scenario), "--out", str(out), "--quiet", *args, timeout_s=150,
                    env=env)
    assert done.returncode == 0, done.stderr[-2000:]
    return summary(out)


def _graph_only_run(tmp_path, scenario, name, *overrides):
    """The same run with the barrier blind to proximity (the GRAPH_ONLY estimator, from a folder on PYTHONPATH)."""
    plugins = tmp_path / "plugins"
    plugins.mkdir(exist_ok=True)
    (plugins / "graph_only.py").write_text(GRAPH_ONLY)
    return _run(tmp_path, scenario, name, *overrides, 'estimation.plugins=["graph_only:GraphOnlyBarrier"]',
                env={"PYTHONPATH": str(plugins)})


def test_the_safety_filter_keeps_crossing_robots_apart_and_without_it_they_collide(tmp_path):
    safe = _run(tmp_path, "crossing.toml", "safe")
    d_c = safe["safety_distance_m"]
    assert safe["min_pairwise_distance_physics_m"] >= d_c - TOLERANCE_M
    assert safe["qp_ms"]["agents"] == [0, 1] and min(safe["qp_ms"]["solves"]) > 0  # the filter bound and solved
    assert safe["final_bearing_error_deg"]["max"] < 5.0  # and they still swap sides
    # the physics-rate figure is the least of what the recording's truth carries
    check = assert_log_validates(tmp_path / "safe", keep=("truth",))
    closest = [p["closest_pair_m"] for payloads in check.payloads.values() for p in payloads if p["closest_pair_m"] >= 0]
    assert closest and min(closest) == pytest.approx(safe["min_pairwise_distance_physics_m"])
    assert (tmp_path / "safe" / "plots" / "closest_pair.png").stat().st_size > 0

    unsafe = _run(tmp_path, "crossing.toml", "unsafe", 'control.safety="none"', "world.track_closest_pair=true")
    assert unsafe["min_pairwise_distance_physics_m"] < 0.2  # the control experiment: they meet
    assert "qp_ms" not in unsafe


def test_crossing_robots_that_are_not_graph_neighbours_meet_when_the_barrier_sees_the_graph_only(tmp_path):
    """crossing.toml's 0 and 1 see only the anchors: proximity sensing is all that keeps them apart (above)."""
    blind = _graph_only_run(tmp_path, "crossing.toml", "graph-only", "world.record=false")
    assert blind["min_pairwise_distance_physics_m"] < blind["safety_distance_m"] - TOLERANCE_M


def test_flocking_on_a_knn_graph_keeps_robots_that_are_not_neighbours_apart(tmp_path):
    """Issue 30's case: 8 robots, D_c = 0.6 m, knn:4 from a random start; graph-only rows let two robots that are
    not neighbours meet (measured 0.024 m at seed 1), proximity rows keep them D_c apart."""
    case = ("agents.count=8", 'graph.edges="knn:4"', "control.safety_distance_m=0.6", "duration_s=6",
            "world.record=false")
    safe = _run(tmp_path, "flocking10.toml", "knn", *case)
    assert safe["status"] == "completed" and safe["alive_at_end"] == 8
    assert safe["min_pairwise_distance_physics_m"] >= 0.6 - TOLERANCE_M
    blind = _graph_only_run(tmp_path, "flocking10.toml", "knn-graph-only", *case)
    assert blind["min_pairwise_distance_physics_m"] < 0.6 - TOLERANCE_M


def test_flocking_from_a_random_start_never_breaks_the_safety_distance(tmp_path):
    """One of `zenflock bench flocking`'s 20 starts (that bench runs them all)."""
    s = _run(tmp_path, "flocking10.toml", "flock", "duration_s=6", "seed=3", "world.record=false")
    assert s["status"] == "completed" and s["alive_at_end"] == 10
    assert s["min_pairwise_distance_physics_m"] >= s["safety_distance_m"] - TOLERANCE_M
    assert s["min_pairwise_distance_physics_m"] <= s["min_pairwise_distance_m"] + 1e-9  # physics rate sees more
    assert s["qp_ms"]["agents"] == list(range(10)) and min(s["qp_ms"]["solves"]) >= 100


def test_flocking_after_a_tracked_target_keeps_its_centroid_on_the_target(tmp_path):
    s = _run(tmp_path, "poster-follow.toml", "follow", "world.record=false")
    e = s["estimation"]
    assert e["target_filter"] == "kcf" and len(e["target_rmse_m"]) == 10
    assert s["messages"]["dropped_injected"] > 0  # the 20 % loss acted
    assert e["formation_tracking_rmse_m"] <= 2.0 * e["centralized_rmse_m"]
    assert s["min_pairwise_distance_physics_m"] >= s["safety_distance_m"] - TOLERANCE_M
