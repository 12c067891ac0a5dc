"""Laws written outside the project, in a file beside a scenario, run in `zenflock run` (measured from log.mcap truth);
a law that raises holds its robot with the reason and the run goes on; a bad module:Class is one line, exit 2."""

import json
import textwrap

import numpy as np
import pytest
from mcap.reader import make_reader

from tests.deploy.conftest import summary, zenflock

pytestmark = pytest.mark.processes

SCENARIO = """
name = "{name}"
seed = 5
duration_s = {duration_s}
dimension = 2
mode = "lockstep"
[agents]
count = 3
vehicle = "point"
initial = [[0.0, 0.0], [0.0, 2.0], [0.0, 4.0]]
[graph]
edges = "complete"
[formation]
shape = "polygon"
scale_m = 2.0
[control]
law = "{law}"
rate_hz = 20.0
max_speed_mps = 1.0
[control.params]
{params}
"""

LAWS = '''
from agent.algorithm import Estimator, Law, Observation


class Drift(Law):
    """Every robot drifts along x at params['vx'] m/s."""

    def velocity(self, obs: Observation) -> tuple[float, float, float]:
        return (self.params["vx"], 0.0, 0.0)


class MeanOfIds(Law):
    """Shares its id; drifts along x at params['k'] times the mean of the ids its neighbours shared."""

    def share(self, obs):
        return {"id": [self.agent_id]}

    def velocity(self, obs):
        ids = [s.values["id"][0] for s in obs.shares.values() if "id" in s.values]
        return (self.params["k"] * sum(ids) / len(ids) if ids else 0.0, 0.0, 0.0)


class Brittle(Law):
    """Drifts like Drift, but robot params['who'] raises once its clock passes params['after_s']."""

    def velocity(self, obs):
        if self.agent_id == self.params["who"] and obs.time_s > self.params["after_s"]:
            raise ZeroDivisionError("the law divided by zero")
        return (0.2, 0.0, 0.0)


class Halve(Estimator):
    """An estimator stage: tells the law half of params['vx'] (obs.estimates), and shares what it told."""

    def estimate(self, obs):
        return obs.replace(estimates={**obs.estimates, "vx": 0.5 * self.params["vx"]})

    def share(self, obs):
        return {"told_vx": [0.5 * self.params["vx"]]}


class FromEstimate(Law):
    """Drifts at the velocity the estimator stage put in obs.estimates, once a neighbour's estimator shared it."""

    def velocity(self, obs):
        heard = any("told_vx" in s.values for s in obs.shares.values())
        return (obs.estimates["vx"] if heard else 0.0, 0.0, 0.0)


class Fussy(Law):
    """Refuses a negative gain in setup()."""

    def setup(self):
        if self.params.get("gain", 1.0) <= 0:
            raise ValueError(f"gain must be > 0: got {self.params['gain']}")

    def velocity(self, obs):
        return (0.0, 0.0, 0.0)
'''


def write_scenario(folder, name, law, params, duration_s=5.0, extra=""):
    (folder / "my_laws.py").write_text(textwrap.dedent(LAWS))
    path = folder / f"{name}.toml"
    path.write_text(SCENARIO.format(name=name, law=law, params=params, duration_s=duration_s) + extra)
    return path


def truth_x(run_dir):
    """(times_s, x positions (T, N)) of every truth sample in the run's log."""
    times, xs = [], []
    with open(run_dir / "log.mcap", "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if channel.topic.endswith("/world/truth"):
                truth = json.loads(message.data)
                times.append(truth["time_s"])
                xs.append([p[0] for p in truth["positions_m"]])
    order = np.argsort(times, kind="stable")
    return np.asarray(times)[order], np.asarray(xs)[order]


def x_at(times, xs, t):
    return xs[int(np.argmin(np.abs(times - t)))]


def run(path, out):
    """`zenflock run` of a scenario that must succeed; (times_s, x positions) of its truth."""
    result = zenflock("run", str(path), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    return truth_x(out)


def speeds_after_1s_mps(path, out):
    """Each robot's mean x speed over 1-5 s of the run (the first share arrives one step in)."""
    times, xs = run(path, out)
    return (x_at(times, xs, 5.0) - x_at(times, xs, 1.0)) / 4.0


def test_a_law_beside_the_scenario_moves_every_robot_by_its_parameter(tmp_path):
    path = write_scenario(tmp_path, "drift", "my_laws:Drift", "vx = 0.2")
    out = tmp_path / "run"
    times, xs = run(path, out)
    assert times[-1] == pytest.approx(5.0, abs=0.06)
    moved = x_at(times, xs, 5.0) - x_at(times, xs, 0.0)
    assert np.all(np.abs(moved - 1.0) <= 0.1), moved
    assert summary(out)["law"] == "my_laws:Drift"


def test_shared_values_reach_the_neighbours_law(tmp_path):
    """Robot 0 hears ids 1 and 2 (mean 1.5), robot 2 hears 0 and 1 (mean 0.5): 0.15 and 0.05 m/s with k = 0.1."""
    path = write_scenario(tmp_path, "ids", "my_laws:MeanOfIds", "k = 0.1")
    assert speeds_after_1s_mps(path, tmp_path / "run") == pytest.approx([0.15, 0.10, 0.05], abs=0.005)


def test_an_estimator_stage_runs_before_the_law_and_shares_too(tmp_path):
    path = write_scenario(tmp_path, "stages", "my_laws:FromEstimate", "", extra=(
        '[estimation]\nplugins = ["my_laws:Halve"]\n[estimation.params]\nvx = 0.4\n'))
    assert speeds_after_1s_mps(path, tmp_path / "run") == pytest.approx([0.2, 0.2, 0.2], abs=0.005)


def test_a_law_that_raises_holds_its_robot_with_the_reason_and_the_run_goes_on(tmp_path):
    path = write_scenario(tmp_path, "brittle", "my_laws:Brittle", "who = 1\nafter_s = 1.0")
    out = tmp_path / "run"
    times, xs = run(path, out)
    s = summary(out)
    assert s["alive_at_end"] == 3 and s["plugin_errors"] >= 70  # every tick after 1 s, of robot 1 only
    assert s["plugin_failures"] == ["Brittle raised ZeroDivisionError: the law divided by zero"]
    moved = x_at(times, xs, 5.0) - x_at(times, xs, 1.2)
    assert abs(moved[1]) < 0.01  # held
    assert moved[0] == pytest.approx(0.76, abs=0.05) and moved[2] == pytest.approx(0.76, abs=0.05)


@pytest.mark.parametrize("law, params, expected", [
    ("no_such_module:Drift", "", "control.law 'no_such_module:Drift': no module named 'no_such_module'"),
    ("my_laws:Missing", "", "control.law 'my_laws:Missing': module my_laws has no Missing"),
    ("my_laws:Observation", "", "control.law 'my_laws:Observation': Observation is not a subclass of "
                                "agent.algorithm.Law"),
    ("my_laws:Fussy", "gain = -1.0", "control.params: Fussy refused its parameters: ValueError: gain must be > 0"),
    ("not a spec", "", "control.law: expected one of bearing, bearing_distance, ibvr, flocking or module.path:ClassName"),
])
def test_a_bad_law_is_one_line_naming_it_and_exit_2(tmp_path, law, params, expected):
    path = write_scenario(tmp_path, "bad", law, params)
    result = zenflock("run", str(path), "--out", str(tmp_path / "run"), "--quiet", timeout_s=60)
    assert result.returncode == 2, result.stderr[-2000:]
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and expected in lines[0], result.stderr
    assert "Traceback" not in result.stderr and not (tmp_path / "run").exists()
