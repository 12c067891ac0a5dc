"""The operator's push moves the box: a carrying run as processes (`zenflock carry --processes --router`) with no
scheduled push; the real `zenflock push` verb, from another process, pushes the box 5 cm; the run's result.json shows
the formation followed it by about the push (lockstep world, so the displacement does not depend on spare CPU)."""

import asyncio
import json
import subprocess
import sys

import pytest

from deploy.run.processes import free_tcp_port, until_listening
from tests.deploy.conftest import ROOT, zenflock
from transport.carry_messages import CarryStateMsg
from transport.keys import Keys
from transport.messages import decode
from transport.session import SessionConfig, Transport

pytestmark = pytest.mark.processes

SCENARIO = """
name = "carry-operator"
description = "carrying in place; the operator pushes from outside the run"
duration_s = 9.0
[reference]
kind = "operator"
"""
PUSH_DX_M, PUSH_AT_S = 0.05, 1.5  # the push, sent once the carrying clock passes PUSH_AT_S
START_WAIT_S = 180.0  # wall: the start procedure (grasp, lift) of a loaded 2-core machine


async def _push_when_carrying(endpoint: str, swarm: str, run: subprocess.Popen) -> float:
    """Wait for the run's router and its carrying clock past PUSH_AT_S, then `zenflock push` (a process): the carry
    time at which it was sent."""
    assert await until_listening(endpoint, run, timeout_s=60.0), "the carry run's router did not listen"
    with Transport(SessionConfig(connect=(endpoint,))) as t:
        states = t.subscribe(Keys(swarm).carry_state(), maxlen=8)
        deadline = asyncio.get_running_loop().time() + START_WAIT_S
        while asyncio.get_running_loop().time() < deadline and run.poll() is None:
            for item in await states.wait(0.5):
                state = decode(item.payload, CarryStateMsg)
                if state.carry_time_s is not None and state.carry_time_s >= PUSH_AT_S:
                    pushed = await asyncio.to_thread(zenflock, "push", "--dx", str(PUSH_DX_M), "--hold", "4",
                                                     "--router", endpoint, "--swarm", swarm, timeout_s=60)
                    assert pushed.returncode == 0, pushed.stderr[-2000:]
                    return state.carry_time_s
    raise AssertionError("the carry run never reached its carrying phase")


def test_zenflock_push_from_another_process_moves_the_formation_by_the_push(tmp_path):
    scenario = tmp_path / "carry-operator.toml"
    scenario.write_text(SCENARIO)
    endpoint, swarm, out = f"tcp/127.0.0.1:{free_tcp_port()}", "operatorpush", tmp_path / "run"
    run = subprocess.Popen([sys.executable, "-m", "deploy.cli", "carry", str(scenario), "--processes", "--router",
                            endpoint, "--swarm", swarm, "--out", str(out)], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        asyncio.run(asyncio.wait_for(_push_when_carrying(endpoint, swarm, run), START_WAIT_S + 90.0))
        _, stderr = run.communicate(timeout=400)
    finally:
        if run.poll() is None:
            run.terminate()  # the run reaps its children on SIGTERM
            run.communicate(timeout=60)
    assert run.returncode == 0, stderr[-2000:]
    m = json.loads((out / "result.json").read_text())["metrics"]
    assert m["box_dropped"] is False
    moved_x, moved_y = m["formation_moved_xy_m"]
    # the formation follows the box until its displacement is near zero (thesis 5.9): most of the 5 cm along x (measured
    # 0.039 m; the displacement left is within the ~1 cm the follower stops at), none across; without the push 0.0001 m
    assert 0.5 * PUSH_DX_M <= moved_x <= 1.3 * PUSH_DX_M, m
    assert abs(moved_y) < 0.01, m
