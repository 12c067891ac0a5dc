"""Issue 15's quadrotor family, one member through the real runtime: quadrotors settle as point robots do.

3 quadrotors in 3-D, bearing_distance (gain 0.8, one range edge), 0.2 deg bearing noise, lockstep. Measured with
`zenflock run scenarios/quad3.toml --set mode="lockstep" --set sensing.bearing_noise_deg=0.2 --set duration_s=10
--set control.law="bearing_distance" --set 'sensing.range_edges=[[0,1]]' --set control.gain=0.8`: quadrotors
converged at 2.75 s to 0.037 deg, point vehicles at 2.70 s to 0.029 deg; the cascade before issue 15 never converged
(a limit cycle, 0.95 deg at 10 s).
"""

import pytest

from tests.deploy.conftest import SCENARIOS, summary, zenflock

NOISE_DEG = 0.2
POINT_TIME_TO_CONVERGE_S = 2.70  # the same scenario on point vehicles (measured above)


@pytest.mark.processes
def test_three_quadrotors_with_bearing_noise_converge_and_stay_like_point_vehicles(tmp_path):
    out = tmp_path / "quad3-noise"
    result = zenflock("run", str(SCENARIOS / "quad3.toml"), "--out", str(out), "--quiet",
                      "--set", 'mode="lockstep"', "--set", f"sensing.bearing_noise_deg={NOISE_DEG}",
                      "--set", "duration_s=8", "--set", 'control.law="bearing_distance"',
                      "--set", "sensing.range_edges=[[0,1]]", "--set", "control.gain=0.8", timeout_s=120)
    assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    threshold_deg = max(1.0, 3.0 * NOISE_DEG)
    # converged = below the threshold from time_to_converge_s to the end, for at least 2 s
    assert s["converged"] is True and s["final_bearing_error_deg"]["max"] < threshold_deg, s
    assert s["time_to_converge_s"] <= 2.0 * POINT_TIME_TO_CONVERGE_S, s
