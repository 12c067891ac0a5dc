"""The built-in target estimator (agent.target_tracking) as three robots run it, tick by tick, each on its own
measurement and the shares its neighbours sent the tick before: the batch Kalman consensus filter, iteration for
iteration, under loss; and the local_kf baseline ignores its neighbours."""

import numpy as np

from agent.algorithm import Observation, Share, TargetMeasurement
from agent.target_tracking import TargetConsensus
from control.kalman_consensus import KcfParams, LinearModel, inclusive, initial_kcf_state, kcf_step, local_aggregation

PATH = [[1], [0, 2], [1]]
PARAMS = {"consensus": True, "consensus_gain": 0.3, "noise_m": np.sqrt(10.0), "process_noise": 10.0,
          "period_s": 0.05, "prior_m2": 10.0}


def _robots(params):
    return [TargetConsensus(agent_id=i, neighbours=tuple(PATH[i]), desired_positions_m=np.zeros((3, 3)),
                            params=params, dimension=2) for i in range(3)]


def _obs(step, target, shares):
    return Observation(0.05 * step, step, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), np.eye(3), (), shares, target=target)


def _run_live(robots, measurements, delivered):
    """Tick t: robot i takes measurement t and the shares of tick t-1 of the neighbours in delivered[t][i]."""
    shared = [{} for _ in robots]
    estimates = []
    for t, z in enumerate(measurements + [None]):
        now = []
        for i, robot in enumerate(robots):
            shares = {j: Share(shared[j], 0.05) for j in delivered[t][i]} if t else {}
            target = TargetMeasurement(t, tuple(z[i])) if z is not None else None
            robot.estimate(_obs(t, target, shares))
            now.append(robot.share(_obs(t, target, shares)))
        shared = now
        if t:
            estimates.append([robot.estimate_m.copy() for robot in robots])
    return np.array(estimates)


def test_three_robots_sharing_tick_by_tick_are_the_batch_kcf_under_loss():
    rng = np.random.default_rng(11)
    iterations = 40
    truth = np.cumsum(rng.normal(0, np.sqrt(10.0 * 0.05), (iterations, 2)), axis=0)
    measurements = [truth[k] + rng.normal(0, np.sqrt(10.0), (3, 2)) for k in range(iterations)]
    delivered = [[[j for j in PATH[i] if rng.random() >= 0.3] for i in range(3)] for _ in range(iterations + 1)]
    live = _run_live(_robots(PARAMS), measurements, delivered)

    model = LinearModel(np.eye(2), np.sqrt(0.05) * np.eye(2), 10.0 * np.eye(2), (np.eye(2),) * 3,
                        (10.0 * np.eye(2),) * 3)
    state = initial_kcf_state(3, np.zeros(2), 10.0 * np.eye(2))
    for k in range(iterations):
        links = delivered[k + 1]  # iteration k is fused at tick k + 1 from the shares of tick k
        y, s = local_aggregation(model, list(measurements[k]), inclusive(links))
        batch, state = kcf_step(state, y, s, links, model, KcfParams(0.3))
        np.testing.assert_allclose(live[k], batch, atol=1e-9)


def test_local_kf_ignores_its_neighbours_and_matches_the_shadow_baseline():
    rng = np.random.default_rng(12)
    measurements = [rng.normal(0, 3.0, (3, 2)) for _ in range(15)]
    delivered = [PATH] * 16
    kcf = _run_live(_robots(PARAMS), measurements, delivered)
    local_robots = _robots({**PARAMS, "consensus": False})
    local = _run_live(local_robots, measurements, delivered)
    lonely = _run_live(_robots({**PARAMS, "consensus": False}), measurements, [[[], [], []]] * 16)
    np.testing.assert_allclose(local, lonely)
    assert not np.allclose(local, kcf)
    row = local_robots[1].share(_obs(99, None, {}))["target_local"]
    np.testing.assert_allclose(row[1:], local[-1][1])
