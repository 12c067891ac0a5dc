"""What a process of a run imports before it does any work: a bearing7 run starts 9 of them at once, so a heavy
library imported at module level by every agent (filterpy's scipy.stats, scipy.optimize, scipy.spatial: ~1 s of
CPU each, measured with `python -X importtime`) costs seconds of every run in the suite. Each is imported where used."""

import subprocess
import sys

import pytest

from tests.deploy.conftest import ROOT

# libraries only some runs need: the centralized Kalman baseline (filterpy pulls in scipy.stats), the centralized
# localization baseline (scipy.optimize), SO(3) log/random (scipy.spatial.transform); plots (matplotlib, at the end)
HEAVY = ("filterpy", "scipy.stats", "scipy.optimize", "scipy.spatial", "matplotlib", "cv2", "casadi")
# the entry module of each process `zenflock run` starts, as deploy/run/processes.py spawns it (python -m deploy.cli)
ENTRY = {
    "agent": ["agent.process"],
    "supervisor": ["deploy.run.supervisor", "deploy.run.plan", "deploy.run.capacity"],
    "world": ["sim.world_process"],
}


def heavy_modules_after_importing(modules: list[str]) -> list[str]:
    code = (f"import sys, deploy.cli\nfor m in {modules!r}: __import__(m)\n"
            f"print(' '.join(h for h in {HEAVY!r} if h in sys.modules))")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60, cwd=ROOT)
    assert result.returncode == 0, result.stderr[-2000:]
    return result.stdout.split()


@pytest.mark.processes
@pytest.mark.parametrize("process", sorted(ENTRY))
def test_a_run_process_starts_without_the_heavy_libraries_it_may_not_need(process):
    assert heavy_modules_after_importing(ENTRY[process]) == []


@pytest.mark.processes
def test_the_check_sees_a_heavy_import():
    """Control: importing the centralized Kalman baseline's library is reported."""
    assert heavy_modules_after_importing(["filterpy.kalman"])[:2] == ["filterpy", "scipy.stats"]
