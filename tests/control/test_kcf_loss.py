"""KCF under packet loss (issue 5): with 30% of messages lost its RMSE stays within 25% of the loss-free one."""

import numpy as np
import pytest

from control.kalman_consensus import (KcfParams, KcfState, LinearModel, inclusive, initial_kcf_state, kcf_step,
                                      local_aggregation, lossy_links)

PATH = [[1], [0, 2], [1]]


def rmse_after(loss: float, iterations: int = 200, runs: int = 300, seed: int = 7) -> float:
    """Mean over agents and the last 20 iterations of the KCF RMSE, poster set-up (R = Q = 10 I2)."""
    rng = np.random.default_rng(seed)
    link_rng = np.random.default_rng(seed + 1000)
    prior = 10.0 * np.eye(2)
    model = LinearModel(np.eye(2), 0.01 * np.eye(2), 10.0 * np.eye(2), (np.eye(2),) * 3, (10.0 * np.eye(2),) * 3)
    state = KcfState(np.zeros((runs, 3, 2)), initial_kcf_state(3, np.zeros(2), prior).prior_covariance)
    truth = rng.multivariate_normal(np.zeros(2), prior, size=runs)
    errors = []
    for _ in range(iterations):
        z = [truth + rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs) for _ in range(3)]
        heard = lossy_links(PATH, loss, link_rng)
        y, s = local_aggregation(model, z, inclusive(heard))
        estimates, state = kcf_step(state, y, s, heard, model, KcfParams(0.3))
        errors.append(np.sum((estimates - truth[:, None, :]) ** 2, axis=-1))
        truth = truth + 0.01 * rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs)
    rmse = np.sqrt(np.mean(np.array(errors), axis=1))  # (iterations, agents)
    return float(rmse[-20:].mean())


def test_kcf_with_30_percent_loss_stays_within_25_percent_of_loss_free():
    clean, lossy = rmse_after(0.0), rmse_after(0.3)
    assert lossy > clean  # losing messages does cost something
    assert lossy <= 1.25 * clean


def test_total_loss_is_independent_filters():
    heard = lossy_links(PATH, 1.0, np.random.default_rng(0))
    assert heard == [[], [], []] and inclusive(heard) == [[0], [1], [2]]


def test_bad_loss_raises():
    with pytest.raises(ValueError, match="loss"):
        lossy_links(PATH, 1.5, np.random.default_rng(0))
