"""What the supervisor watches go by: a progress bar of sim time, and each process's memory and CPU samples."""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from deploy.run.processes import ProcessGroup
from deploy.run.summary import RunRecord


def _rss_shmem_mb(pid: int) -> float:
    """The part of a process's RSS that is mapped shared memory (Zenoh's pools for large messages), in MB.

    Every process that maps a peer's pool counts its touched pages in its own RSS, so RSS alone
    overstates what a swarm costs; 0 where /proc does not say."""
    try:
        with open(f"/proc/{pid}/status") as status:
            for line in status:
                if line.startswith("RssShmem:"):
                    return int(line.split()[1]) / 1e3
    except (OSError, ValueError, IndexError):
        pass
    return 0.0


def sample_resources(procs: ProcessGroup, record: RunRecord) -> None:
    """Resident memory of every live child, in MB (kept per process for the summary and the soak bench)."""
    import psutil
    for name, child in procs.children.items():
        if child.alive:
            try:
                proc = psutil.Process(child.popen.pid)
                rss = proc.memory_info().rss / 1e6
                cpu = proc.cpu_times()
            except psutil.Error:
                continue
            record.rss_mb.setdefault(name, []).append(rss)
            record.shm_mb.setdefault(name, []).append(_rss_shmem_mb(child.popen.pid))
            record.cpu_s.setdefault(name, []).append((time.monotonic(), cpu.user + cpu.system))
    cpu = psutil.Process().cpu_times()  # this process too: it takes in every status and truth sample
    record.cpu_s.setdefault("supervisor", []).append((time.monotonic(), cpu.user + cpu.system))


class RunProgress:
    """A rich progress bar of sim time with the current max bearing error (silent when disabled)."""

    def __init__(self, duration_s: float, enabled: bool) -> None:
        self.enabled = enabled
        self.duration_s = duration_s
        self._last = 0.0
        if enabled:
            from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn
            self._progress = Progress(TextColumn("sim {task.fields[t]:6.1f} s"), BarColumn(),
                                      TextColumn("max bearing error {task.fields[err]}"), TimeElapsedColumn())
            self._task = self._progress.add_task("run", total=duration_s, t=0.0, err="-")

    def __enter__(self):
        if self.enabled:
            self._progress.start()
        return self

    def __exit__(self, *exc):
        if self.enabled:
            self._progress.stop()

    def update(self, t: float, error_deg: Callable[[], float]) -> None:
        """At most ten times a second: the run at sim time t, and its max bearing error (asked only then)."""
        if self.enabled and time.monotonic() - self._last > 0.1:
            self._last = time.monotonic()
            err = error_deg()
            text = "-" if not np.isfinite(err) else f"{err:8.3f}°"
            self._progress.update(self._task, completed=min(t, self.duration_s), t=t, err=text)
