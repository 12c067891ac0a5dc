"""A firmware process (ArduCopter or PX4 SITL) in its own session and working folder: started with its output in a
log there (ended by the kernel if the process that started it dies), its log's tail read for errors, stopped with its
whole process group (SIGTERM, then SIGKILL)."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path

from deploy.run.processes import term_with_parent

STOP_TIMEOUT_S = 5.0  # how long a firmware process may take to exit after SIGTERM, and after SIGKILL


def start_logged(command: list[str], workdir: Path, log_name: str, env: dict[str, str] | None = None
                 ) -> subprocess.Popen:
    """`command` run in `workdir`, a session (process group) of its own, stdout and stderr into workdir/log_name."""
    with open(workdir / log_name, "w") as log:
        return subprocess.Popen(command, cwd=workdir, env=env, stdin=subprocess.DEVNULL, stdout=log,
                                stderr=subprocess.STDOUT, start_new_session=True,
                                preexec_fn=term_with_parent)


def log_tail(path: Path, chars: int = 2000) -> str:
    """The last `chars` characters of a firmware log ("" when it cannot be read)."""
    try:
        return path.read_text(errors="replace")[-chars:]
    except OSError:
        return ""


def stop_group(process: subprocess.Popen, timeout_s: float = STOP_TIMEOUT_S) -> int:
    """SIGTERM to the process group, SIGKILL after `timeout_s`; the exit code."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(timeout=timeout_s)
    return process.returncode
