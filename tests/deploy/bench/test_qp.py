"""deploy/bench/qp.py: flat figures with SI units for a few neighbour counts."""

import math

import numpy as np

from deploy.bench.qp import bench_qp


def test_bench_qp_returns_flat_si_figures():
    qp = bench_qp(neighbour_counts=[1, 10], repeats=5)
    assert set(qp) >= {"pose_sync_qp_median_s_k1", "pose_sync_qp_median_s_k10", "pose_sync_qp_median_s_at_10"}
    assert all(np.isscalar(v) for v in qp.values()) and all(math.isfinite(v) and v > 0 for v in qp.values())
