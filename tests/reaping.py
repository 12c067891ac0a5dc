"""Ending a process a test started: SIGTERM, then SIGKILL after a grace period, always reaped."""

import subprocess


def terminate_and_reap(proc: subprocess.Popen, grace_s: float = 10.0) -> None:
    """SIGTERM `proc`, SIGKILL it if it is still running after `grace_s`, and wait for it either way."""
    proc.terminate()
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(timeout=10)
