"""`zenflock bench vehicle`: the quadrotor's velocity loop through the whole stack meets the autopilot acceptance.

Sim-time figures in lockstep (deterministic), over both links: Zenoh through the world process (the CLI, once), and
MAVLink through the real endpoint and link code on sim time. Issue 15's acceptance is a 1 m/s step with overshoot
<= 10 % and 2 % settling <= 1.0 s horizontally, <= 1.5 s vertically. A formation's loop closes around this one at up
to about 1 Hz, so the loop must also follow a 1 Hz setpoint (gain and phase), and hold the step without offset.
"""

import json

import pytest

from deploy.bench.vehicle import bench_vehicle
from tests.deploy.conftest import zenflock

MAX_OVERSHOOT = 0.10
MAX_SETTLING_S = {"x": 1.0, "y": 1.0, "z": 1.5}
MAX_STEADY_STATE_ERROR = 0.005  # of the step, over the hold's last 0.5 s
MIN_GAIN_1HZ = 0.8
MIN_PHASE_DEG_1HZ = -60.0       # a formation loop crossing over near 1 Hz keeps its phase margin


def _assert_autopilot_like(figures: dict) -> None:
    for axis in "xyz":
        assert figures[f"{axis}_overshoot"] <= MAX_OVERSHOOT, (axis, figures)
        assert figures[f"{axis}_settling_time_s"] is not None, (axis, figures)
        assert figures[f"{axis}_settling_time_s"] <= MAX_SETTLING_S[axis], (axis, figures)
        assert abs(figures[f"{axis}_steady_state_error"]) <= MAX_STEADY_STATE_ERROR, (axis, figures)
        assert figures[f"{axis}_gain_1hz"] >= MIN_GAIN_1HZ, (axis, figures)
        assert figures[f"{axis}_phase_deg_1hz"] >= MIN_PHASE_DEG_1HZ, (axis, figures)


@pytest.mark.processes
def test_bench_vehicle_over_zenoh_in_lockstep_meets_the_acceptance_and_writes_json_and_plot(tmp_path):
    out = tmp_path / "vehicle.json"
    result = zenflock("bench", "vehicle", "--quick", "--json", str(out), timeout_s=180)
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert (figures["vehicle"], figures["link"], figures["mode"]) == ("quadrotor", "zenoh", "lockstep")
    assert "x_settling_time_s" in result.stdout  # the table
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    _assert_autopilot_like(figures)


@pytest.mark.slow
def test_bench_vehicle_over_mavlink_in_lockstep_meets_the_acceptance():
    figures = bench_vehicle("quadrotor", "mavlink", quick=True, lockstep=True)
    assert figures["mode"].startswith("lockstep")
    _assert_autopilot_like(figures)


def test_bench_vehicle_refuses_a_point_vehicle_over_mavlink_and_unknown_names():
    from deploy.user_errors import UsageError
    for vehicle, link in (("point", "mavlink"), ("blimp", "zenoh"), ("quadrotor", "radio")):
        with pytest.raises(UsageError):
            bench_vehicle(vehicle, link)
