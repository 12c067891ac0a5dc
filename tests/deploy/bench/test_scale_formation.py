"""The formation `bench scale` flies (issue 15 item 4): a jittered grid on knn:6, bearing-rigid, forms from the
bench's perturbed start in the batch simulator; from a random start over its extent it does not in the same time
(why the bench reports both starts apart)."""

import numpy as np

from control.batch_sim import simulate_bearing_formation
from control.graphs import edges_from_spec
from control.rigidity import bearing_rigidity
from deploy.bench.scale import PERTURBED_SPREAD_M, scale_formation


def _worst_after(desired: np.ndarray, edges, seconds: float, spread_m: float) -> float:
    rng = np.random.default_rng(3)
    start = desired.copy()
    start[:, :2] += rng.uniform(-spread_m, spread_m, (len(desired), 2))
    out = simulate_bearing_formation(start, desired, edges, gain=2.0, max_speed_mps=1.0, dt_s=0.05,
                                     steps=int(seconds / 0.05), dimension=2)
    return float(out["bearing_error_deg"][-1].max())


def test_the_grid_is_rigid_and_forms_from_the_perturbed_start():
    n = 120
    grid = np.zeros((n, 3))
    grid[:, :2] = scale_formation(n)
    edges = edges_from_spec("knn:6", grid)
    assert bearing_rigidity(grid, edges, 2).rigid
    assert _worst_after(grid, edges, 20.0, PERTURBED_SPREAD_M) < 1.0
    extent = float(np.ptp(grid[:, :2], axis=0).max())
    assert _worst_after(grid, edges, 20.0, extent / 2) > 1.0  # a random start over the extent: not in 20 s
