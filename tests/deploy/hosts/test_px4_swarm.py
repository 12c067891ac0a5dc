"""`zenflock run scenarios/px4sitl3.toml --px4 PX4_BUILD`: three PX4 SITL copters (PX4's own firmware with its SIH
quadrotor, built locally, ZENFLOCK_PX4) take off, fly a 3-D bearing formation with world.vehicles = external, land and
are reaped; and the mixed 2 + 2 swarm with ArduCopter SITL (ZENFLOCK_ARDUCOPTER too).

Measured (issue 33, 2 cores under load): px4sitl3 armed, flew, landed and reaped all three, but its bearings wandered
between 1 and 10 deg and ended at 6.1 deg max (30 s runs: see docs/measured.md): PX4 SIH's reported positions (GPS sim
noise 0.2 m per fix through its EKF, velocity estimate 0.2-0.3 m/s off its truth) move a 4 m edge's bearing by
degrees. So the PX4 runs assert the flight (armed, airborne, landed, reaped, nothing rejected) and a bound that a
broken formation (still at its 25-50 deg start) fails, not the < 1 deg the ArduCopter swarm meets."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.hosts.px4_sitl import PX4_ENV, px4_build_dir
from deploy.hosts.sitl import ARDUCOPTER_ENV, arducopter_binary

pytestmark = [pytest.mark.processes, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[3]


def _running(binary: Path) -> list[int]:
    """pids of the processes running `binary`."""
    found = []
    for proc in Path("/proc").iterdir():
        try:
            if proc.name.isdigit() and os.path.realpath(proc / "exe") == os.path.realpath(binary):
                found.append(int(proc.name))
        except OSError:
            continue
    return found


def _run(tmp_path, scenario: str, flags: list[str], binaries: list[Path], count: int,
         max_bearing_error_deg: float) -> dict:
    before = {b: set(_running(b)) for b in binaries}
    out = tmp_path / "run"
    done = subprocess.run([sys.executable, "-m", "deploy.cli", "run", str(ROOT / "scenarios" / scenario), *flags,
                           "--out", str(out), "--quiet", "--set", "duration_s=30.0"],
                          cwd=ROOT, capture_output=True, text=True, timeout=480)
    assert done.returncode == 0, done.stderr[-3000:]
    summary = json.loads((out / "summary.json").read_text())
    print({k: summary[k] for k in ("time_to_converge_s", "final_bearing_error_deg", "messages", "external_vehicles")})
    assert summary["status"] == "completed"
    assert summary["final_bearing_error_deg"]["max"] < max_bearing_error_deg
    assert summary["external_vehicles"] == {"landed": list(range(count)), "not_landed": {}}
    assert summary["messages"]["rejected"] == 0
    assert all((out / "logs" / f"sitl-{i}.log").is_file() for i in range(count))  # kept; their folders are gone
    assert all({p.suffix for p in (out / "logs" / f"sitl-{i}").glob("*")} & {".ulg", ".BIN"}
               for i in range(count))  # each firmware's own flight logs (PX4's ULog, ArduPilot's DataFlash)
    for b in binaries:
        assert set(_running(b)) <= before[b]  # every instance reaped
    return summary


def test_three_px4_sih_copters_fly_the_formation_land_and_are_reaped(tmp_path):
    build = px4_build_dir()
    if build is None:
        pytest.skip(f"{PX4_ENV} is unset: it names a locally built PX4 SITL build folder (build/px4_sitl_default)")
    _run(tmp_path, "px4sitl3.toml", ["--px4", str(build)], [build / "bin" / "px4"], 3, 15.0)


def test_a_mixed_swarm_of_two_arducopter_and_two_px4_copters_flies_one_formation(tmp_path):
    build, binary = px4_build_dir(), arducopter_binary()
    if build is None or binary is None:
        pytest.skip(f"{PX4_ENV} and {ARDUCOPTER_ENV} name the PX4 build folder and the ArduCopter SITL binary: "
                    f"{'neither is' if build is None and binary is None else 'one is not'} set")
    _run(tmp_path, "mixed-sitl4.toml", ["--sitl", str(binary), "--px4", str(build)], [build / "bin" / "px4", binary], 4, 15.0)
