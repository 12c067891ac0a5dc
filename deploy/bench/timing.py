"""Wall time of repeated calls, for the in-process benches (qp, formation)."""

from __future__ import annotations

import time
from typing import Callable

import numpy as np


def call_durations_s(function: Callable[[], object], repeats: int) -> np.ndarray:
    """(repeats,) wall times in s of `repeats` calls of `function()`, one after the other."""
    durations = np.empty(repeats)
    for k in range(repeats):
        start = time.perf_counter()
        function()
        durations[k] = time.perf_counter() - start
    return durations
