"""Reproductions of the Cal Poly poster: Kalman consensus filter RMSE table (Fig. 3) and CBF pose-sync flocking."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from control.cbf_flocking import FlockingParams, SafetyParams
from control.flocking_sim import simulate_flocking
from control.formation_metrics import min_pairwise_distance_m
from control.kalman_consensus import (
    KcfParams,
    KcfState,
    LinearModel,
    centralized_filter,
    centralized_step,
    inclusive,
    initial_kcf_state,
    kcf_step,
    local_aggregation,
)
from control.so3 import perturb_rotations
from deploy.reproductions import plotting

TABLE_ITERATIONS = (5, 10, 20, 50, 100, 150, 200)
POSTER_RMSE_M = {
    "agent_1": [1.528, 1.370, 0.994, 0.674, 0.504, 0.420, 0.368],
    "agent_2": [1.707, 1.463, 1.210, 0.861, 0.669, 0.563, 0.501],
    "agent_3": [1.470, 1.064, 0.826, 0.621, 0.462, 0.383, 0.355],
}
PATH = [[1], [0, 2], [1]]
CONSENSUS_GAIN = 0.3
STEP_S = 0.01


def _filter_bank(runs, groups, neighbours, eps, prior):
    state = initial_kcf_state(3, np.zeros(2), prior)
    return {"state": KcfState(np.zeros((runs, 3, 2)), state.prior_covariance), "groups": groups,
            "neighbours": neighbours, "params": KcfParams(eps), "errors": []}


def poster_kcf(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Poster Fig. 3: KCF RMSE of 3 agents at iterations 5..200 (R = Q = 10 I2) beside the centralized Kalman filter."""
    runs = seeds or 300
    rng = np.random.default_rng(2007)
    prior = 10.0 * np.eye(2)
    model = LinearModel(np.eye(2), STEP_S * np.eye(2), 10.0 * np.eye(2), (np.eye(2),) * 3, (10.0 * np.eye(2),) * 3)
    banks = {
        "kcf": _filter_bank(runs, inclusive(PATH), PATH, CONSENSUS_GAIN, prior),
        "independent": _filter_bank(runs, [[0], [1], [2]], PATH, 0.0, prior),
    }
    central = [centralized_filter(model, np.zeros(2), prior) for _ in range(runs)]
    central_errors = []
    truth = rng.multivariate_normal(np.zeros(2), prior, size=runs)
    for _ in range(max(TABLE_ITERATIONS)):
        z = [truth + rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs) for _ in range(3)]
        for bank in banks.values():
            y, s = local_aggregation(model, z, bank["groups"])
            estimates, bank["state"] = kcf_step(bank["state"], y, s, bank["neighbours"], model, bank["params"])
            bank["errors"].append(np.sum((estimates - truth[:, None, :]) ** 2, axis=-1))
        best = np.array([centralized_step(kf, [z[0][r], z[1][r], z[2][r]]) for r, kf in enumerate(central)])
        central_errors.append(np.sum((best - truth) ** 2, axis=-1))
        truth = truth + STEP_S * rng.multivariate_normal(np.zeros(2), 10.0 * np.eye(2), size=runs)
    rmse = {name: np.sqrt(np.mean(np.array(bank["errors"]), axis=1)) for name, bank in banks.items()}  # (steps, 3)
    central_rmse = np.sqrt(np.mean(np.array(central_errors), axis=1))
    index = [k - 1 for k in TABLE_ITERATIONS]
    iterations = np.arange(1, max(TABLE_ITERATIONS) + 1)
    curves = {f"KCF agent {i + 1}": rmse["kcf"][:, i] for i in range(3)}
    curves.update({f"independent agent {i + 1}": rmse["independent"][:, i] for i in range(3)})
    curves["centralized KF"] = central_rmse
    plotting.lines(out_dir / "rmse.png", iterations, curves, xlabel="iteration", ylabel="RMSE (m)",
                   title=f"KCF vs centralized, {runs} Monte Carlo runs", hline=1.0)
    metrics = {
        "runs": runs,
        "rmse_at_200_m": [float(v) for v in rmse["kcf"][-1]],
        "centralized_rmse_at_200_m": [float(central_rmse[-1])] * 3,
        "independent_rmse_at_200_m": [float(v) for v in rmse["independent"][-1]],
        "rmse_table_m": {f"agent_{i + 1}": [float(rmse["kcf"][k, i]) for k in index] for i in range(3)},
        "centralized_rmse_table_m": [float(central_rmse[k]) for k in index],
        "independent_rmse_table_m": {f"agent_{i + 1}": [float(rmse["independent"][k, i]) for k in index] for i in range(3)},
        "percent_iterations_rmse_above_1m": [float(100 * np.mean(rmse["kcf"][:, i] > 1.0)) for i in range(3)],
        "table_iterations": list(TABLE_ITERATIONS),
        # the live run's figure (one run's RMSE over its iterations 20..200), here over the Monte Carlo runs
        "rmse_iterations_20_200_m": [float(np.sqrt(np.mean(np.array(banks["kcf"]["errors"])[20:, :, i])))
                                     for i in range(3)],
        "centralized_rmse_iterations_20_200_m": [float(np.sqrt(np.mean(np.array(central_errors)[20:])))] * 3,
        "independent_rmse_iterations_20_200_m": [
            float(np.sqrt(np.mean(np.array(banks["independent"]["errors"])[20:, :, i]))) for i in range(3)],
    }
    metrics["rmse_over_centralized"] = [k / metrics["centralized_rmse_iterations_20_200_m"][0]
                                        for k in metrics["rmse_iterations_20_200_m"]]
    paper = {
        "rmse_at_200_m": [POSTER_RMSE_M[f"agent_{i}"][-1] for i in (1, 2, 3)],
        "rmse_table_m": POSTER_RMSE_M,
        "percent_iterations_rmse_above_1m": [9.5, 16.0, 6.0],
    }
    notes = (f"common 2-D target x(k+1) = x(k) + B w, B = {STEP_S} I (a {STEP_S} s step), Q = R = 10 I2, P(0) = 10 I2; "
             f"3 sensors on a path graph sharing measurements (J_i = N_i + i), consensus gain {CONSENSUS_GAIN}; "
             "RMSE over Monte Carlo runs at each iteration; 'independent' = eps 0, own measurement only")
    return {"metrics": metrics, "paper": paper, "notes": notes}


def poster_flocking(out_dir: Path, seeds: int | None, quick: bool = False) -> dict:
    """Poster Fig. 4-5 (Ibuki 2020): N rigid bodies, pose sync with zeroing-CBF collision avoidance, beacon following."""
    runs = seeds or 3
    safety = SafetyParams(barrier_gain=1.0, safety_distance_m=0.5)
    params = FlockingParams(position_gain=0.5, attitude_gain=1.0, beacon_weight=1.0, safety=safety)
    count = 6
    complete = [[j for j in range(count) if j != i] for i in range(count)]
    beacon = np.array([4.0, 2.0, 1.0])
    minimum, spreads, beacon_gaps = [], [], []
    for run in range(runs):
        rng = np.random.default_rng(400 + run)
        positions = rng.uniform(-2.0, 2.0, (count, 3))
        while min_pairwise_distance_m(positions) <= 1.2 * safety.safety_distance_m:  # start safe: h_ij(0) > 0
            positions = rng.uniform(-2.0, 2.0, (count, 3))
        rotations = perturb_rotations(np.tile(np.eye(3), (count, 1, 1)), 0.8, rng)
        out = simulate_flocking(positions, rotations, complete, params, dt_s=0.02, steps=50 if quick else 500, detection_radius_m=2.0,
                                beacon_m=beacon)
        minimum.append(float(out["min_distance_m"].min()))
        spreads.append(float(out["attitude_spread_deg"][-1]))
        beacon_gaps.append(float(np.linalg.norm(out["positions"][-1].mean(axis=0) - beacon)))
        if run == 0:
            plotting.lines(out_dir / "min_distance.png", out["time_s"], {"min pairwise distance (m)": out["min_distance_m"]},
                           xlabel="time (s)", ylabel="m", title="CBF flocking: separation", hline=safety.safety_distance_m)
            plotting.lines(out_dir / "attitude.png", out["time_s"], {"attitude spread (deg)": out["attitude_spread_deg"]},
                           xlabel="time (s)", ylabel="deg", title="CBF flocking: attitude synchronisation")
            plotting.trajectories_xy(out_dir / "trajectories.png", out["positions"], out["positions"][-1], [],
                                     title="CBF flocking toward a beacon")
    metrics = {
        "runs": runs,
        "agents": count,
        "min_distance_m": min(minimum),
        "safety_distance_m": safety.safety_distance_m,
        "final_attitude_spread_deg": max(spreads),
        "final_centroid_to_beacon_m": max(beacon_gaps),
    }
    paper = {"min_distance_m": ">= D_c (zeroing CBF, Ibuki et al. 2020)", "final_attitude_spread_deg": "synchronised"}
    notes = ("6 bodies uniform in a 4 m cube (at least 1.2 D_c apart), attitudes within ~0.8 rad of each other, complete sync graph, collision "
             "constraints for agents within 2 m, k_c = 1, D_c = 0.5 m, k_p = 0.5, k_e = 1, beacon at (4, 2, 1) m, "
             "dt 0.02 s for 10 s; one OSQP solve per agent per step")
    return {"metrics": metrics, "paper": paper, "notes": notes}
