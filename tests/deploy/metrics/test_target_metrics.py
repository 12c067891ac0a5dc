"""The supervisor's centralized target filter (deploy.metrics.target) rebuilt from shares equals the batch
centralized Kalman filter on the same measurements, and skips robots that measured nothing."""

import numpy as np
import pytest

from agent.target_tracking import INFO_SHARE
from control.kalman_consensus import LinearModel, centralized_filter, centralized_step
from deploy.metrics.target import TargetRecord, centralized_errors_m


def test_centralized_errors_from_shared_information_equal_the_batch_filter():
    rng = np.random.default_rng(5)
    record, truth = TargetRecord(), np.zeros(2)
    model = LinearModel(np.eye(2), np.sqrt(0.05) * np.eye(2), 10.0 * np.eye(2), (np.eye(2),) * 3,
                        (10.0 * np.eye(2),) * 3)
    kf = centralized_filter(model, np.zeros(2), 10.0 * np.eye(2))
    expected = {}
    for k in range(30):
        z = truth + rng.normal(0, 3.0, (3, 2))
        for i in range(3):
            u = z[i] / 10.0
            record.add_share(i, {INFO_SHARE: [float(k), *u, 0.1, 0.0, 0.0, 0.1, 0.0, 0.0]})
        record.add_share(3, {INFO_SHARE: [float(k), 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]})  # out of range
        record.add_truth(k, truth.tolist())
        expected[k] = float(np.linalg.norm(centralized_step(kf, list(z)) - truth))
        truth = truth + rng.normal(0, np.sqrt(10.0 * 0.05), 2)
    got = centralized_errors_m(record, np.sqrt(10.0), 10.0, 0.05, 10.0)
    assert got.keys() == expected.keys()
    np.testing.assert_allclose([got[k] for k in expected], list(expected.values()), rtol=1e-9)


def test_a_target_filter_without_a_target_or_faster_than_control_is_refused_naming_the_key():
    import pytest

    from deploy.run.plan import make_plan
    from transport.session import SessionConfig
    from deploy.scenario import ScenarioError, parse_scenario

    with pytest.raises(ScenarioError, match="needs a \\[target\\] section"):
        parse_scenario({"estimation": {"target": "kcf"}})
    with pytest.raises(ScenarioError, match="target.rate_hz = 50.0 exceeds control.rate_hz = 20.0"):
        parse_scenario({"target": {"rate_hz": 50.0}})
    plan = make_plan(parse_scenario({"target": {"rate_hz": 10.0}, "estimation": {"target": "local_kf"}}),
                     SessionConfig())
    assert plan.world.target.every_steps == 2 and plan.agents[0].target == "local_kf"
    assert plan.agents[0].target_period_s == 0.1


def test_local_frames_carry_estimates_and_measurements_to_the_world_with_the_positions_gauge():
    """frame = local: what the robots estimate in their common frame (a rotation and shift of the world nobody knows)
    is carried back by the rigid motion that fits their estimated positions to the true ones."""
    from deploy.metrics.target import _in_world, rigid_gauge
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    world_to_common = Rotation.from_euler("z", 2.1).as_matrix()
    shift = np.array([7.0, -3.0, 0.5])
    truth = rng.normal(0, 3, (5, 3))
    rotation, offset = rigid_gauge(truth @ world_to_common.T + shift, truth)
    assert rotation @ world_to_common == pytest.approx(np.eye(3), abs=1e-9)
    assert rotation @ shift + offset == pytest.approx(np.zeros(3), abs=1e-9)
    record, r = TargetRecord(), 10.0
    target_world = np.array([1.0, 2.0])
    common = (world_to_common @ np.array([*target_world, 0.0]) + shift)[:2]
    record.add_truth(0, target_world.tolist())
    record.estimates_m[0] = {0: common}
    record.local_m[0] = {0: common}
    record.information[0] = {0: common / r}
    world = _in_world(record, [(0.0, rotation, offset)], 0.05, np.sqrt(r))
    assert world.estimates_m[0][0] == pytest.approx(target_world, abs=1e-9)
    assert world.information[0][0] * r == pytest.approx(target_world, abs=1e-9)
    assert np.linalg.norm(record.estimates_m[0][0] - target_world) > 1.0  # control: uncarried, far off
