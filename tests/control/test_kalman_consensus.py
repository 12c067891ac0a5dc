"""Tests for control.kalman_consensus: eps = 0 equals independent Kalman filters; KCF RMSE close to centralized."""

import numpy as np
import pytest
from filterpy.kalman import KalmanFilter

from control.kalman_consensus import (
    KcfParams,
    LinearModel,
    centralized_filter,
    centralized_step,
    inclusive,
    initial_kcf_state,
    kcf_step,
    local_aggregation,
)

PATH = [[1], [0, 2], [1]]


def _model(process_scale=0.01):
    return LinearModel(
        np.array([[1.0, 0.1], [0.0, 1.0]]), process_scale * np.eye(2), 10.0 * np.eye(2),
        (np.eye(2), np.array([[1.0, 0.0]]), np.array([[1.0, 1.0]])),
        (10.0 * np.eye(2), np.array([[4.0]]), np.array([[2.0]])),
    )


def _measure(model, x, rng):
    return [h @ x + rng.multivariate_normal(np.zeros(len(r)), r) for h, r in zip(model.observation, model.measurement_covariance)]


def test_zero_consensus_gain_equals_independent_kalman_filters():
    rng = np.random.default_rng(0)
    model = _model()
    groups = inclusive(PATH)
    state = initial_kcf_state(3, np.zeros(2), 5.0 * np.eye(2))
    filters = []
    for group in groups:
        kf = KalmanFilter(dim_x=2, dim_z=sum(model.observation[j].shape[0] for j in group))
        kf.F, kf.Q = model.transition, model.process_noise()
        kf.H = np.vstack([model.observation[j] for j in group])
        sizes = [model.measurement_covariance[j].shape[0] for j in group]
        kf.R = np.zeros((sum(sizes), sum(sizes)))
        offset = 0
        for j, size in zip(group, sizes):
            kf.R[offset : offset + size, offset : offset + size] = model.measurement_covariance[j]
            offset += size
        kf.x, kf.P = np.zeros(2), 5.0 * np.eye(2)
        filters.append(kf)
    x = np.array([1.0, 0.5])
    for _ in range(50):
        z = _measure(model, x, rng)
        y, s = local_aggregation(model, z, groups)
        estimates, state = kcf_step(state, y, s, PATH, model, KcfParams(0.0))
        for i, (kf, group) in enumerate(zip(filters, groups)):
            kf.update(np.concatenate([z[j] for j in group]))
            np.testing.assert_allclose(estimates[i], kf.x, rtol=0, atol=1e-12)
            kf.predict()
            np.testing.assert_allclose(state.prior_covariance[i], kf.P, rtol=0, atol=1e-12)
        x = model.transition @ x + model.noise_input @ rng.multivariate_normal(np.zeros(2), model.process_covariance)


def test_node_seeing_all_sensors_equals_centralized_filter():
    rng = np.random.default_rng(1)
    model = _model()
    state = initial_kcf_state(1, np.zeros(2), 5.0 * np.eye(2))
    kf = centralized_filter(model, np.zeros(2), 5.0 * np.eye(2))
    x = np.array([0.3, -0.2])
    for _ in range(30):
        z = _measure(model, x, rng)
        y, s = local_aggregation(model, z, [[0, 1, 2]])
        estimate, state = kcf_step(state, y, s, [[]], model, KcfParams(0.0))
        np.testing.assert_allclose(estimate[0], centralized_step(kf, z), atol=1e-12)




def test_kcf_at_200_iterations_is_within_10_percent_of_centralized():
    rng = np.random.default_rng(3)
    model = LinearModel(np.eye(2), 0.01 * np.eye(2), 10.0 * np.eye(2), (np.eye(2),) * 3, (10.0 * np.eye(2),) * 3)
    runs = 400
    truth = rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs)
    kcf = initial_kcf_state(3, np.zeros(2), 10.0 * np.eye(2))
    kcf = type(kcf)(np.zeros((runs, 3, 2)), kcf.prior_covariance)
    central = initial_kcf_state(1, np.zeros(2), 10.0 * np.eye(2))
    central = type(central)(np.zeros((runs, 1, 2)), central.prior_covariance)
    independent = type(kcf)(np.zeros((runs, 3, 2)), kcf.prior_covariance)
    for _ in range(200):
        z = [truth + rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs) for _ in range(3)]
        y, s = local_aggregation(model, z, inclusive(PATH))
        estimates, kcf = kcf_step(kcf, y, s, PATH, model, KcfParams(0.3))
        y_own, s_own = local_aggregation(model, z, [[0], [1], [2]])
        alone, independent = kcf_step(independent, y_own, s_own, PATH, model, KcfParams(0.0))
        y_all, s_all = local_aggregation(model, z, [[0, 1, 2]])
        best, central = kcf_step(central, y_all, s_all, [[]], model, KcfParams(0.0))
        errors = np.sqrt(np.mean(np.sum((estimates - truth[:, None]) ** 2, axis=-1), axis=0))
        alone_errors = np.sqrt(np.mean(np.sum((alone - truth[:, None]) ** 2, axis=-1), axis=0))
        best_error = np.sqrt(np.mean(np.sum((best[:, 0] - truth) ** 2, axis=-1)))
        truth = truth + 0.01 * rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs)
    assert np.all(errors <= 1.10 * best_error)
    assert np.all(alone_errors > 1.15 * best_error)  # without sharing and consensus the gap is real

def test_params_and_model_are_validated():
    with pytest.raises(ValueError, match="consensus_gain must be >= 0"):
        KcfParams(-0.1)
    with pytest.raises(ValueError, match="positive definite"):
        LinearModel(np.eye(2), np.eye(2), np.eye(2), (np.eye(2),), (np.zeros((2, 2)),))


def test_the_per_node_kernels_reproduce_the_batch_filter_step_for_step_under_loss():
    """What a live agent runs (measurement_information + kcf_node_step on its own and its neighbours' shares) is the
    batch kcf_step: same estimates and priors over 30 lossy iterations of the poster's 3-agent path."""
    from control.kalman_consensus import kcf_node_step, lossy_links, measurement_information

    rng = np.random.default_rng(3)
    path = [[1], [0, 2], [1]]
    model = LinearModel(np.eye(2), 0.05 * np.eye(2), 10.0 * np.eye(2), (np.eye(2),) * 3, (10.0 * np.eye(2),) * 3)
    state = initial_kcf_state(3, np.zeros(2), 10.0 * np.eye(2))
    means, covs = state.prior_mean.copy(), state.prior_covariance.copy()
    truth = np.array([1.0, -2.0])
    for _ in range(30):
        z = [truth + rng.normal(0, 3.0, 2) for _ in range(3)]
        z[2] = None if rng.random() < 0.3 else z[2]  # agent 2 out of range some iterations
        links = lossy_links(path, 0.3, rng)
        info = [measurement_information(np.eye(2), 10.0 * np.eye(2), zj) for zj in z]
        filled = [zj if zj is not None else np.zeros(2) for zj in z]
        masked = LinearModel(model.transition, model.noise_input, model.process_covariance, model.observation,
                             tuple(10.0 * np.eye(2) if zj is not None else 1e300 * np.eye(2) for zj in z))
        y, s = local_aggregation(masked, filled, inclusive(links))
        batch, state = kcf_step(state, y, s, links, model, KcfParams(0.3))
        shared = means.copy()  # every node's x_bar_j as shared before this iteration's updates
        for i in range(3):
            group = inclusive(links)[i]
            yi = sum(info[j][0] for j in group)
            si = sum(info[j][1] for j in group)
            x_hat, means[i], covs[i] = kcf_node_step(means[i], covs[i], yi, si, shared[links[i]], model.transition,
                                                     model.process_noise(), 0.3)
            np.testing.assert_allclose(x_hat, batch[i], atol=1e-9)
        np.testing.assert_allclose(means, state.prior_mean, atol=1e-9)
        np.testing.assert_allclose(covs, state.prior_covariance, atol=1e-9)
        truth = truth + 0.05 * rng.normal(0, 3.0, 2)
