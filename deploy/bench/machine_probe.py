"""How fast the machine was when a benchmark ran: realtime figures of a 2-core VM swing with its neighbours.

The same 500-agent command wanted 2.2-2.4 cores for its agents at one stop and took 1.2-1.3 at the next (trees a few
commits apart; per process from /proc), and which part was the machine could not be told afterwards: figures without
the machine's state beside them cannot be compared. Three are printed with the benchmark's: the time of a fixed
pure-Python workload (the kind an agent's tick is made of) and the load average just before the run, and the share of
CPU time the hypervisor gave to other guests (steal, /proc/stat) during it.
"""

from __future__ import annotations

import os
import statistics
import time
from pathlib import Path

PROBE_REPEATS = 7


def _workload() -> float:
    """Small float arithmetic, tuples and dict look-ups: 100,000 bearing-like updates (~20 ms here)."""
    table = {j: (0.1 * j, 0.2, 0.3) for j in range(16)}
    total = 0.0
    for k in range(100_000):
        x, y, z = table[k & 15]
        n = (x * x + y * y + z * z) ** 0.5
        total += x / n - y * z
    return total


def python_probe_ms(repeats: int = PROBE_REPEATS) -> float:
    """Median wall time (ms) of the fixed workload; lower is faster (this 2-core VM, quiet: ~20 ms)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        _workload()
        times.append((time.perf_counter() - start) * 1e3)
    return round(statistics.median(times), 2)


def cpu_ticks(stat: Path = Path("/proc/stat")) -> tuple[int, int] | None:
    """(steal, total) jiffies of all CPUs so far; None where /proc/stat is not there."""
    try:
        fields = stat.read_text().split("\n", 1)[0].split()
    except OSError:
        return None
    values = [int(v) for v in fields[1:9]]  # user nice system idle iowait irq softirq steal
    return values[7], sum(values)


def steal_fraction(before: tuple[int, int] | None, after: tuple[int, int] | None) -> float | None:
    """The share of CPU time stolen by the hypervisor between two cpu_ticks() readings."""
    if before is None or after is None or after[1] <= before[1]:
        return None
    return round((after[0] - before[0]) / (after[1] - before[1]), 4)


def load_average() -> float | None:
    """The 1-minute load average (runnable processes): what else wanted the cores before the run."""
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None
