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


@pytest.fixture
def router_process():
    """A `zenflock router` on a free loopback port, terminated after the test."""
    from deploy.processes import free_tcp_port, until_listening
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
