"""Child processes of a run: spawned (never forked) with their logs in the run folder, always reaped."""

from __future__ import annotations

import asyncio
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path



def free_tcp_port(other_than: tuple[int, ...] = ()) -> int:
    """A currently free TCP port on 127.0.0.1, none of `other_than` (ports picked but not yet bound: the kernel may
    hand out a released port again, and a viewer given the same port twice did not start)."""
    while True:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if port not in other_than:
            return port


async def until_listening(endpoint: str, popen: subprocess.Popen, timeout_s: float = 60.0) -> bool:
    """True once `endpoint` ("tcp/HOST:PORT", e.g. a router just spawned) accepts a TCP connection; False if `popen`
    exits first or `timeout_s` passes. A client opened before its router listens fails after Zenoh's connect timeout,
    which a loaded machine's router start can outlast."""
    host, port = endpoint.split("/", 1)[-1].rsplit(":", 1)  # tcp/ or tls/: both listen on TCP
    deadline = time.monotonic() + timeout_s
    while popen.poll() is None and time.monotonic() < deadline:
        try:
            _, writer = await asyncio.wait_for(asyncio.open_connection(host, int(port)), 1.0)
            writer.close()
            return True
        except (OSError, asyncio.TimeoutError):
            await asyncio.sleep(0.05)  # poll interval of this bounded wait
    return False


def term_with_parent() -> None:
    """A `preexec_fn` for a program we start (a firmware, a server, a rosmaster): the kernel sends it SIGTERM when the
    thread that started it dies (Linux's PR_SET_PDEATHSIG), so a SIGKILLed parent leaves no orphan; elsewhere nothing."""
    if sys.platform != "linux":
        return
    import ctypes
    PR_SET_PDEATHSIG = 1
    ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGTERM)


PARENT_PID_ENV = "ZENFLOCK_PARENT_PID"


def exit_with_parent() -> None:
    """In a child of a run: SIGTERM ourselves (a clean shutdown) if the supervisor that spawned us dies.

    A SIGKILLed supervisor cannot reap its children; this keeps them from running on as orphans.
    """
    import threading
    parent = os.environ.get(PARENT_PID_ENV)
    if not parent or not parent.isdigit():
        return

    def watch() -> None:
        while os.getppid() == int(parent):
            time.sleep(0.5)
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(10)
        os.kill(os.getpid(), signal.SIGKILL)  # shutdown hung: do not linger

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


def run_child(body, name: str) -> None:
    """A child process's body (it ends with its supervisor); with ZENFLOCK_PROFILE=DIR, under cProfile into
    DIR/<name>.prof (CPU of the main thread, not wall time)."""
    exit_with_parent()
    folder = os.environ.get("ZENFLOCK_PROFILE")
    if not folder:
        body()
        return
    import cProfile
    Path(folder).mkdir(parents=True, exist_ok=True)
    profile = cProfile.Profile(time.thread_time)
    try:
        profile.runcall(body)
    finally:
        profile.dump_stats(str(Path(folder) / f"{name}.prof"))


def child_env() -> dict[str, str]:
    env = dict(os.environ)
    env[PARENT_PID_ENV] = str(os.getpid())
    env.setdefault("MUJOCO_GL", "egl")
    # Mesa's llvmpipe (the renderer here: no GPU) rasterises on helper threads it starts with each GL context, in the
    # normal scheduling class whatever the world's render thread takes (SCHED_RR): they waited behind the agents and
    # the render thread with them. Rasterised on the render thread itself, vision7 at 25 Hz dropped 35 of 5250
    # exposures instead of 1995-2114 (render 3.4 instead of 9.1-9.5 ms a frame, wall), back to back (docs/measured.md)
    env.setdefault("LP_NUM_THREADS", "0")
    env.setdefault("PYTHONUNBUFFERED", "1")
    # the children validate their scenario with no pydantic plug-in: skipping the entry-point scan and the plug-in
    # hooks of every model took a third off importing deploy.scenario (1.02 s -> 0.66 s, loaded) in every process
    env.setdefault("PYDANTIC_DISABLE_PLUGINS", "__all__")
    # one BLAS thread per process: a hundred agents on two cores must not each spin a thread pool
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        env[var] = "1"
    return env


@dataclass
class Child:
    name: str
    popen: subprocess.Popen
    log_path: Path

    @property
    def alive(self) -> bool:
        return self.popen.poll() is None


@dataclass
class ProcessGroup:
    """Every process a run started; `close()` terminates what is left, SIGKILL after a grace period."""

    log_dir: Path
    children: dict[str, Child] = field(default_factory=dict)

    def spawn(self, name: str, args: list[str], *, module: str = "deploy.cli", in_log_dir: bool = False,
              prefix: tuple[str, ...] = ()) -> Child:
        """`python -m module args...` with its output in logs/<name>.log (run there when in_log_dir); `prefix` runs
        it through a launcher that execs it (`ip netns exec NS`: the child keeps the launcher's pid)."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        log = open(log_path, "ab")
        popen = subprocess.Popen([*prefix, sys.executable, "-m", module, *args], stdout=log, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, env=child_env(),
                                 cwd=self.log_dir if in_log_dir else None)
        log.close()
        child = self.children[name] = Child(name, popen, log_path)
        return child

    def spawn_program(self, name: str, argv: list[str], env: dict[str, str]) -> Child:
        """A program that is not ours (Debian's rosmaster) with `env` on top of the children's, its output in
        logs/<name>.log; reaped with the others."""
        self.log_dir.mkdir(parents=True, exist_ok=True)
        log_path = self.log_dir / f"{name}.log"
        with open(log_path, "ab") as log:
            popen = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     env={**child_env(), **env})
        child = self.children[name] = Child(name, popen, log_path)
        return child

    def kill(self, name: str) -> None:
        child = self.children.get(name)
        if child is not None and child.alive:
            child.popen.send_signal(signal.SIGKILL)
            child.popen.wait(timeout=5)

    def wait_all(self, names: list[str], timeout_s: float) -> list[str]:
        """Wait for the named children to exit; returns those still running at the deadline."""
        deadline = time.monotonic() + timeout_s
        for name in names:
            child = self.children.get(name)
            if child is None:
                continue
            try:
                child.popen.wait(timeout=max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                pass
        return [n for n in names if n in self.children and self.children[n].alive]

    def terminate(self, names: list[str], grace_s: float = 3.0) -> None:
        for name in names:
            child = self.children.get(name)
            if child is not None and child.alive:
                child.popen.send_signal(signal.SIGTERM)
        for name in self.wait_all(names, grace_s):
            self.children[name].popen.kill()
            self.children[name].popen.wait(timeout=5)

    def close(self) -> None:
        self.terminate(list(self.children))

    def tail(self, name: str, lines: int = 5) -> str:
        child = self.children.get(name)
        if child is None or not child.log_path.exists():
            return ""
        return "\n".join(child.log_path.read_text(errors="replace").splitlines()[-lines:])
