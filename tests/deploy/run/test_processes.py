"""deploy/run/processes.py's wait for a just-spawned router: true once its port accepts, false when it died first."""

import asyncio
import socket
import subprocess
import sys

import pytest

from deploy.run.processes import free_tcp_port, until_listening


class Running:
    def poll(self):
        return None


class Exited:
    def poll(self):
        return 1


def test_until_listening_sees_the_port_accept_and_gives_up_when_the_process_exits():
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()
        endpoint = f"tcp/127.0.0.1:{server.getsockname()[1]}"
        assert asyncio.run(until_listening(endpoint, Running(), timeout_s=5.0)) is True
    closed = f"tcp/127.0.0.1:{free_tcp_port()}"
    assert asyncio.run(until_listening(closed, Exited(), timeout_s=5.0)) is False  # at once: nothing will listen
    assert asyncio.run(until_listening(closed, Running(), timeout_s=0.3)) is False  # bounded


def test_a_free_port_is_none_of_the_ports_already_picked(monkeypatch):
    import deploy.run.processes as processes
    handed_out = iter([5000, 5000, 5001])  # the kernel may hand a released port out again

    class Socket:
        def __init__(self, *args):
            self.port = next(handed_out)

        def __enter__(self):
            return self

        def __exit__(self, *exc):
            return False

        def bind(self, address):
            pass

        def getsockname(self):
            return ("127.0.0.1", self.port)

    monkeypatch.setattr(processes.socket, "socket", Socket)
    assert free_tcp_port() == 5000
    assert free_tcp_port(other_than=(5000,)) == 5001


LAUNCHER = """
import subprocess, sys
from deploy.run.processes import term_with_parent
child = subprocess.Popen(["sleep", "60"], preexec_fn=term_with_parent if sys.argv[1] == "on" else None)
print(child.pid, flush=True)
sys.stdin.read()
"""


def orphan_after_sigkilled_launcher(mode: str) -> bool:
    """A launcher starts `sleep 60` (with term_with_parent or not) and is SIGKILLed: whether the sleep outlives it by
    5 s (the orphan is killed after)."""
    import os
    import signal
    import subprocess
    import sys
    import time
    launcher = subprocess.Popen([sys.executable, "-c", LAUNCHER, mode], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                text=True)
    child = int(launcher.stdout.readline())
    launcher.kill()
    launcher.wait(timeout=10)
    deadline = time.monotonic() + 5.0
    while time.monotonic() < deadline:
        if not os.path.exists(f"/proc/{child}") or open(f"/proc/{child}/stat").read().split()[2] == "Z":
            return False
        time.sleep(0.05)  # poll interval of this bounded wait
    os.kill(child, signal.SIGKILL)
    return True


@pytest.mark.processes
def test_a_program_started_with_term_with_parent_dies_with_its_killed_launcher():
    assert not orphan_after_sigkilled_launcher("on")
    assert orphan_after_sigkilled_launcher("off")  # the control: without it the program runs on as an orphan


_GL_THREADS = """
import os
os.environ.setdefault("MUJOCO_GL", "egl")
import mujoco
model = mujoco.MjModel.from_xml_string("<mujoco><worldbody><geom type='sphere' size='1'/></worldbody></mujoco>")
renderer = mujoco.Renderer(model, 24, 32)
renderer.update_scene(mujoco.MjData(model))
renderer.render()
print(sum(open(f"/proc/self/task/{t}/comm").read().startswith("llvmpipe") for t in os.listdir("/proc/self/task")))
"""


def _llvmpipe_threads(env: dict[str, str]) -> int:
    """How many llvmpipe rasteriser threads a child with `env` has once it drew a frame."""
    done = subprocess.run([sys.executable, "-c", _GL_THREADS], env=env, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr[-2000:]
    return int(done.stdout.split()[-1])


@pytest.mark.processes
def test_a_child_draws_on_its_own_thread_not_on_llvmpipes_normal_class_helpers():
    """The world's render thread takes SCHED_RR; llvmpipe's helper threads would not (sim/camera_render_thread.py)."""
    from deploy.run.processes import child_env
    env = child_env()
    without = {k: v for k, v in env.items() if k != "LP_NUM_THREADS"}
    if _llvmpipe_threads(without) == 0:  # the control: a child without the setting starts them (on llvmpipe)
        pytest.skip("the GL here is not Mesa's llvmpipe")
    assert _llvmpipe_threads(env) == 0
