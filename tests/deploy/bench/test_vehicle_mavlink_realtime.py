"""`zenflock bench vehicle --link mavlink`: the realtime path the verb takes (router and world processes, the world's
MAVLink endpoints, the agent's MAVLink link on wall time). Realtime depends on spare CPU, so the bounds are what held
under load (load average 47 on 2 cores, 2026-12-25): x settling 0.59 s, overshoot 3.1 %, 1 Hz gain 1.00, phase
-40 deg, as in lockstep. Before the bench bounded its setpoint stamps (vehicle_drive.py, TELEMETRY_PERIOD_S), the
same load gave no settling, a 1 Hz gain of 1.92 and a phase of +37 deg: the response led its setpoint."""

import json

import pytest

from tests.deploy.conftest import zenflock


@pytest.mark.processes
def test_bench_vehicle_over_mavlink_in_realtime_follows_the_step(tmp_path):
    out = tmp_path / "vehicle.json"
    result = zenflock("bench", "vehicle", "--link", "mavlink", "--quick", "--json", str(out), timeout_s=300)
    assert result.returncode == 0, result.stderr[-2000:]
    figures = json.loads(out.read_text())
    assert (figures["vehicle"], figures["link"], figures["mode"]) == ("quadrotor", "mavlink", "realtime")
    assert out.with_suffix(".png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for axis in "xyz":
        assert figures[f"{axis}_overshoot"] <= 0.10, (axis, figures)
        assert abs(figures[f"{axis}_steady_state_error"]) <= 0.01, (axis, figures)
        rise = figures[f"{axis}_rise_time_s"]
        assert rise is not None and 0.02 < rise < 1.0, (axis, figures)  # 10-90 %: 0.15 s quiet, within the hold
        settling = figures[f"{axis}_settling_time_s"]
        assert settling is not None and settling <= 1.5, (axis, figures)  # acceptance 1.0 (lockstep), here looser
        assert 0.7 <= figures[f"{axis}_gain_1hz"] <= 1.3, (axis, figures)
        assert -90.0 <= figures[f"{axis}_phase_deg_1hz"] <= 0.0, (axis, figures)  # a lag, never a lead


def test_a_setpoint_is_stamped_no_later_than_one_telemetry_period_after_the_newest_report():
    """The world stands still while it is starved of CPU: 0.5 s without a report puts a setpoint at the last report's
    time plus one telemetry period, not 0.5 s ahead of the world (which made the response lead its setpoint)."""
    from deploy.bench.vehicle_drive import TELEMETRY_PERIOD_S, setpoint_sim_time_s
    assert setpoint_sim_time_s(10.0, 100.0, 100.01) == pytest.approx(10.01)  # between reports: the wall time since
    assert setpoint_sim_time_s(10.0, 100.0, 100.5) == pytest.approx(10.0 + TELEMETRY_PERIOD_S)
    assert setpoint_sim_time_s(10.0, 100.0, 99.9) == 10.0  # a report stamped after now (clock reads apart)
