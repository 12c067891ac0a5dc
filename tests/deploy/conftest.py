"""Shared helpers for tests that run whole scenarios as real processes."""

import asyncio
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCENARIOS = ROOT / "scenarios"


def zenflock(*args: str, timeout_s: float = 240.0, env: dict | None = None) -> subprocess.CompletedProcess:
    """Run the CLI as a user would, bounded in time."""
    full_env = dict(os.environ, **(env or {}))
    return subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True,
                          timeout=timeout_s, cwd=ROOT, env=full_env)


def summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def kept_pace(s: dict) -> bool:
    """Whether a realtime run had the CPU, by its own figures (summary `kept_pace`: realtime factor, stalls, world
    overruns, agents' missed deadlines; deploy/run/reproducibility.py). A realtime test asserts convergence and
    timing only where this is True; otherwise the run still completed, and its summary names what it missed (a
    warning in the test report says the convergence check was not made, and why)."""
    assert s["mode"] == "realtime" and s["reproducible"] is False, s["mode"]
    assert s["status"] == "completed", s.get("failure")
    assert isinstance(s["kept_pace"], bool) and s["kept_pace"] is (s["pace_missed_because"] == []), s
    if not s["kept_pace"]:
        import warnings
        warnings.warn(f"{s['scenario']}: no spare CPU, convergence not asserted: {'; '.join(s['pace_missed_because'])}",
                      stacklevel=2)
    return s["kept_pace"]


BEARING7_8S = ("bearing7.toml", ["--set", "duration_s=8"])  # converged at 5.7 s


@pytest.fixture(scope="session")
def bearing7_8s_run(tmp_path_factory) -> Path:
    """`zenflock run bearing7.toml --set duration_s=8`, once a session: the run alone that the reference summary
    (test_reference_summaries.py) and the run split over two routers (test_multihost.py) are both compared with."""
    out = tmp_path_factory.mktemp("bearing7-8s") / "run"
    scenario, extra = BEARING7_8S
    result = zenflock("run", str(SCENARIOS / scenario), "--out", str(out), "--quiet", *extra)
    assert result.returncode == 0, result.stderr[-2000:]
    return out


@pytest.fixture
def router_process():
    """A `zenflock router` on a free loopback port, terminated after the test."""
    from deploy.run.processes import free_tcp_port, until_listening
    procs = []

    def start(connect: str | None = None, extra: tuple[str, ...] = (), scheme: str = "tcp") -> str:
        endpoint = f"{scheme}/127.0.0.1:{free_tcp_port()}"
        args = [sys.executable, "-m", "deploy.cli", "router", "--listen", endpoint, *extra]
        if connect:
            args += ["--connect", connect]
        proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        procs.append(proc)
        assert asyncio.run(until_listening(endpoint, proc, timeout_s=30.0)), f"router on {endpoint} not listening"
        return endpoint

    yield start
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)
