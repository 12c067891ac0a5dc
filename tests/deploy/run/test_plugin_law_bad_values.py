"""A plug-in law that returns a NaN velocity or shares NaN / oversized values: the run holds that robot, counts
plugin_errors, names the reason, and no NaN reaches any command, share or state in the run's log."""

import json
import math
import textwrap

import numpy as np
import pytest

from tests.deploy.conftest import summary, zenflock
from tests.deploy.run.run_log import at, channel_messages, truth_positions

pytestmark = pytest.mark.processes

SCENARIO = """
name = "badvalues"
seed = 5
duration_s = 4.0
dimension = 2
mode = "lockstep"
[agents]
count = 4
vehicle = "point"
initial = [[0.0, 0.0], [0.0, 2.0], [0.0, 4.0], [0.0, 6.0]]
[graph]
edges = "complete"
[formation]
shape = "polygon"
scale_m = 2.0
[control]
law = "bad_laws:Unruly"
rate_hz = 20.0
max_speed_mps = 1.0
[control.params]
after_s = 1.0
"""

LAWS = '''
from agent.algorithm import Law


class Unruly(Law):
    """Drifts along x at 0.2 m/s; after params['after_s'] robot 1 returns a NaN velocity, robot 2 shares a NaN,
    robot 3 shares 10000 floats under one name. Robot 0 stays well-behaved."""

    def share(self, obs):
        late = obs.time_s > self.params["after_s"]
        if late and self.agent_id == 2:
            return {"x": [float("nan")]}
        if late and self.agent_id == 3:
            return {"x": [0.0] * 10000}
        return {"x": [0.0]}

    def velocity(self, obs):
        if self.agent_id == 1 and obs.time_s > self.params["after_s"]:
            return (float("nan"), 0.0, 0.0)
        return (0.2, 0.0, 0.0)
'''


def _finite_everywhere(value, where: str, null_ok: bool) -> None:
    """Every number in a decoded JSON message is finite; msgspec writes NaN as null, which only a share's range_m
    may be (NaN: not measured), so elsewhere a null fails too."""
    if isinstance(value, dict):
        for k, v in value.items():
            _finite_everywhere(v, f"{where}.{k}", null_ok)
    elif isinstance(value, list):
        for k, v in enumerate(value):
            _finite_everywhere(v, f"{where}[{k}]", null_ok)
    elif isinstance(value, float):
        assert math.isfinite(value), where
    else:
        assert value is not None or null_ok, where


def test_nan_and_oversized_plugin_values_hold_the_robot_and_never_reach_the_wire(tmp_path):
    (tmp_path / "bad_laws.py").write_text(textwrap.dedent(LAWS))
    path = tmp_path / "badvalues.toml"
    path.write_text(SCENARIO)
    out = tmp_path / "run"
    result = zenflock("run", str(path), "--out", str(out), "--quiet")
    assert result.returncode == 0, result.stderr[-2000:]
    checked = 0
    for suffix in ("/cmd", "/share", "/state", "/world/truth", "/status"):
        for topic, _, encoding, data in channel_messages(out, suffix):
            if encoding == "json":
                text = data.decode()
                assert "NaN" not in text and "Infinity" not in text, (topic, text[:300])
                _finite_everywhere(json.loads(text), topic, null_ok=suffix in ("/share", "/status"))
                checked += 1
    assert checked > 1000  # commands, shares, states and truth of 4 s of 4 robots were all read
    s = summary(out)
    assert s["alive_at_end"] == 4
    assert s["plugin_errors"] >= 3 * 50  # robots 1, 2 and 3, every tick after 1 s (3 s at 20 Hz, 60 each)
    reasons = s["plugin_failures"]
    assert any("velocity() returned a non-finite velocity (nan" in r for r in reasons), reasons
    assert any("share()['x']: not finite" in r for r in reasons), reasons
    assert any("share()['x']: 10000 floats, at most" in r for r in reasons), reasons
    times, positions = truth_positions(out)
    moved = at(times, positions, 4.0)[:, 0] - at(times, positions, 1.3)[:, 0]
    assert moved[0] == pytest.approx(0.2 * 2.7, abs=0.05)  # the good robot drifts on
    assert np.all(np.abs(moved[1:]) < 0.01), moved  # each bad one is held
    assert np.all(np.isfinite(positions))
