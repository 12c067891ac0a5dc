"""The target part of summary.json's `estimation` block: each agent's RMSE of its [target] estimate, the same for
the no-consensus baseline on the same measurements, and a centralized Kalman filter over every robot's measurements
(the optimal baseline), all from what the supervisor received (the agents' shares and the world's truth)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from agent.target_tracking import ESTIMATE_SHARE, FINAL_SHARE, FUSION_SHARE, INFO_SHARE, LOCAL_SHARE, info_rows
from control.kalman_consensus import LinearModel, centralized_filter

SETTLE_ITERATIONS = 20  # the RMSEs leave out the first iterations (the prior's transient), as a settled figure


@dataclass
class TargetRecord:
    """What the supervisor keeps of a [target] run: truth per iteration k, every agent's shared measurement
    information u_i = R^-1 z_i, and its per-iteration estimates (KCF and the local baseline)."""

    truth_m: dict[int, np.ndarray] = field(default_factory=dict)
    information: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)  # k -> agent -> u_i
    estimates_m: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)  # agent -> k -> x_hat_i at fusion
    final_m: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)      # agent -> k -> x_hat_i, window closed
    local_m: dict[int, dict[int, np.ndarray]] = field(default_factory=dict)      # agent -> k -> x_hat_i (no consensus)
    centroid_error_m: dict[int, tuple[float, float]] = field(default_factory=dict)  # k -> (t, |centroid - x(k)|)
    fusion: dict[int, tuple[int, ...]] = field(default_factory=dict)  # agent -> its latest (on time, late, too old, malformed)

    def add_centroid(self, k: int, time_s: float, positions_m: np.ndarray) -> None:
        """control.follow = target: how far the formation's centroid (x, y of every vehicle) is from the target."""
        if k in self.truth_m and k not in self.centroid_error_m:
            centroid = np.asarray(positions_m, dtype=float)[:, :2].mean(axis=0)
            self.centroid_error_m[k] = (float(time_s), float(np.linalg.norm(centroid - self.truth_m[k])))

    def add_truth(self, k: int, target_m) -> None:
        if k >= 0 and k not in self.truth_m and len(target_m) >= 2:
            self.truth_m[k] = np.asarray(target_m[:2], dtype=float)

    def add_share(self, agent: int, values) -> None:
        for k, u, big_u, _ in info_rows(values.get(INFO_SHARE)):
            if big_u.any():  # U_i = 0: out of range, nothing measured
                self.information.setdefault(k, {})[agent] = u
        counts = values.get(FUSION_SHARE)
        if counts is not None and len(counts) == 4:
            self.fusion[agent] = tuple(int(c) for c in counts)
        final = values.get(FINAL_SHARE)
        if final is not None and len(final) % 3 == 0:
            for at in range(0, len(final), 3):
                self.final_m.setdefault(agent, {})[int(final[at])] = np.asarray(final[at + 1:at + 3], dtype=float)
        for name, into in ((ESTIMATE_SHARE, self.estimates_m), (LOCAL_SHARE, self.local_m)):
            row = values.get(name)
            if row is not None and len(row) == 3:
                into.setdefault(agent, {})[int(row[0])] = np.asarray(row[1:], dtype=float)


RESTART_GAP_ITERATIONS = 5  # an agent's estimates that resume after a longer gap come from a restarted filter


def _settled(errors: dict[int, float]) -> list[float]:
    """The errors after the first SETTLE_ITERATIONS of each run of the filter: from k = 0, and again after a gap
    (a killed and restarted robot's filter starts from its prior again)."""
    out, start, previous = [], 0, None
    for k in sorted(errors):
        if previous is not None and k - previous > RESTART_GAP_ITERATIONS:
            start = k
        if k - start >= SETTLE_ITERATIONS:
            out.append(errors[k])
        previous = k
    return out


def _restarts(errors: dict[int, float]) -> int:
    ks = sorted(errors)
    return sum(b - a > RESTART_GAP_ITERATIONS for a, b in zip(ks, ks[1:]))


def _rmse(errors: dict[int, float]) -> float | None:
    settled = _settled(errors)
    return float(np.sqrt(np.mean(np.square(settled)))) if settled else None


def target_period_s(scenario) -> float:
    """The time between the target's measurement iterations: [target] rate_hz's, or in vision mode the camera's
    (the target is measured in each robot's exposure of the camera period)."""
    rate_hz = scenario.control.rate_hz
    hz = scenario.sensing.camera_hz if scenario.sensing.mode == "vision" else scenario.target.rate_hz
    return max(1, int(round(rate_hz / hz))) / rate_hz


def centralized_errors_m(target: TargetRecord, noise_m: float, process_noise: float, period_s: float,
                         prior_m2: float) -> dict[int, float]:
    """k -> |x_hat(k) - x(k)| of the centralized KF (filterpy) fusing, each iteration, every measurement received."""
    model = LinearModel(np.eye(2), np.sqrt(period_s) * np.eye(2), process_noise * np.eye(2), (np.eye(2),),
                        (noise_m ** 2 * np.eye(2),))
    kf = centralized_filter(model, np.zeros(2), prior_m2 * np.eye(2))
    r = noise_m ** 2 * np.eye(2)
    errors = {}
    for k in range(max(target.truth_m, default=-1) + 1):
        measured = target.information.get(k, {})
        if measured:
            z = np.concatenate([r @ u for _, u in sorted(measured.items())])  # z_i = R u_i
            count = len(measured)
            kf.update(z, R=np.kron(np.eye(count), r), H=np.tile(np.eye(2), (count, 1)))
        if k in target.truth_m:
            errors[k] = float(np.linalg.norm(kf.x - target.truth_m[k]))
        kf.predict()
    return errors


GAUGE_STEP_S = 0.25  # frame = local: the common frame's placement in the world is fitted again this often


def rigid_gauge(estimated_m: np.ndarray, truth_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the rigid motion x -> R x + t taking the estimated positions (N, 3) closest to the true ones in least
    squares (Umeyama without scale): where the team's common frame lies in the world."""
    estimated, truth = np.asarray(estimated_m, dtype=float), np.asarray(truth_m, dtype=float)
    e_mean, t_mean = estimated.mean(axis=0), truth.mean(axis=0)
    u, _, vt = np.linalg.svd((truth - t_mean).T @ (estimated - e_mean))
    rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
    return rotation, t_mean - rotation @ e_mean


def common_frame_gauges(record) -> list[tuple[float, np.ndarray, np.ndarray]]:
    """frame = local: [(t, R, t_vec)], every GAUGE_STEP_S, of the common frame in the world, fitted on the agents'
    latest reported positions T_i (StatusMsg.estimated_position_m) against their true positions at those reports."""
    from deploy.metrics.estimation import _truth_at  # the truth sample of an instant, as the estimation block takes

    latest: dict[int, tuple[float, np.ndarray]] = {}
    gauges, next_s = [], -np.inf
    for time_s, agent, _, position in sorted(record.estimates, key=lambda row: row[0]):
        if len(position) != 3:
            continue
        latest[agent] = (time_s, np.asarray(position, dtype=float))
        if time_s < next_s or len(latest) < 3:
            continue
        truth = [_truth_at(record, t) for t, _ in latest.values()]
        if any(x is None for x in truth):
            continue
        agents = list(latest)
        gauge = rigid_gauge(np.array([latest[i][1] for i in agents]), np.array([x[i] for x, i in zip(truth, agents)]))
        gauges.append((time_s, *gauge))
        next_s = time_s + GAUGE_STEP_S
    return gauges


def _in_world(target: TargetRecord, gauges, period_s: float, noise_m: float) -> TargetRecord:
    """The record with every estimate and measurement of the common frame carried to the world by the gauge of its
    iteration's time (the latest fitted before it; the first one before any): frame = local."""
    times = np.array([g[0] for g in gauges])

    def carry(k: int, xy: np.ndarray) -> np.ndarray:
        _, rotation, offset = gauges[max(0, int(np.searchsorted(times, k * period_s, side="right")) - 1)]
        return (rotation @ np.array([xy[0], xy[1], 0.0]) + offset)[:2]  # a planar target: the height is the offset's

    def carried(rows: dict[int, dict[int, np.ndarray]]) -> dict:
        return {a: {k: carry(k, x) for k, x in per.items()} for a, per in rows.items()}

    r = noise_m ** 2  # u_i = R^-1 z_i, R = sigma^2 I: z_i = r u_i carries as a point, R (isotropic) stays R
    return TargetRecord(truth_m=target.truth_m, centroid_error_m=target.centroid_error_m, fusion=target.fusion,
                        estimates_m=carried(target.estimates_m), local_m=carried(target.local_m),
                        final_m=carried(target.final_m),
                        information={k: {a: carry(k, r * u) / r for a, u in per.items()}
                                     for k, per in target.information.items()})


def target_summary(record) -> tuple[dict | None, dict]:
    """(the target keys of the `estimation` block, or None without an estimated target; arrays for the plot).

    target_rmse_m: each agent's x_hat_i(k) as final, once k left its filter's window with every neighbour's
    information for k that came within it (agent.target_tracking); target_rmse_at_fusion_m: as fused at k's own
    tick, what the control used then (equal with no late information).

    frame = local: the robots estimate the target in their common frame, which lies somewhere in the world (the
    gauge of rotation consensus and localization); the estimates and the measurements the centralized filter fuses
    are carried to the world with the rigid motion that fits the team's estimated positions to the true ones. The
    formation's tracking error (its true centroid against the true target) needs no gauge."""
    s = record.plan.scenario
    target = record.target
    if s.target is None or s.estimation.target == "none" or not target.estimates_m:
        return None, {}
    period_s = target_period_s(s)
    gauged = False
    if s.estimation.frame == "local":
        gauges = common_frame_gauges(record)
        if gauges:
            target = _in_world(target, gauges, period_s, s.target.measurement_noise_m)
            gauged = True
    agents = sorted(target.estimates_m)

    def errors(estimates: dict[int, np.ndarray]) -> dict[int, float]:
        return {k: float(np.linalg.norm(x - target.truth_m[k])) for k, x in estimates.items() if k in target.truth_m}

    at_fusion = {i: errors(target.estimates_m[i]) for i in agents}
    # x_hat_i(k) once k left the filter's window (its late information in); a run shorter than the window: at fusion
    per_agent = {i: errors(target.final_m[i]) if target.final_m.get(i) else at_fusion[i] for i in agents}
    local = {i: errors(target.local_m.get(i, {})) for i in agents}
    central = centralized_errors_m(target, s.target.measurement_noise_m, s.target.process_noise, period_s,
                                   s.estimation.target_prior_m2)
    rmse = [_rmse(per_agent[i]) for i in agents]
    central_rmse = _rmse(central)
    block = {
        "target_filter": s.estimation.target,
        "target_agents": agents,
        "target_iterations": max((max(e, default=-1) + 1 for e in at_fusion.values()), default=0),
        "target_rmse_from_iteration": SETTLE_ITERATIONS,
        "target_rmse_m": rmse,
        "target_rmse_at_fusion_m": [_rmse(at_fusion[i]) for i in agents],
        "local_kf_rmse_m": [_rmse(local[i]) for i in agents],
        "target_filter_restarts": [_restarts(per_agent[i]) for i in agents],  # a killed robot's filter started again
        "centralized_rmse_m": central_rmse,
        "target_rmse_over_centralized": [r / central_rmse if r is not None and central_rmse else None for r in rmse],
        "target_frame": "common frame, carried to the world by the estimated positions' gauge" if gauged else "world",
    }
    if s.estimation.target == "kcf":  # each neighbour's iteration as the agent took it (agent.target_tracking)
        counts = [target.fusion.get(i, (0, 0, 0, 0)) for i in agents]
        block["target_late_iterations"] = s.estimation.target_late_iterations
        for at, name in enumerate(("on_time", "late", "too_old", "malformed")):
            block[f"target_fused_{name}" if at < 2 else f"target_{name}"] = [c[at] for c in counts]
    if s.control.follow == "target":
        block.update(_tracking(target, s.duration_s))
        tracking = block["formation_tracking_rmse_m"]
        block["formation_tracking_over_centralized"] = (tracking / central_rmse if tracking is not None and central_rmse
                                                        else None)
    series = {"central": central, "agents": per_agent}
    return block, series


def _tracking(target: TargetRecord, duration_s: float) -> dict:
    """control.follow = target: the RMSE of the formation centroid's distance to the true target over the run's
    second half (the formation has caught up by then), and its ratio to the centralized filter's RMSE."""
    from_s = 0.5 * duration_s
    late = [e for t, e in target.centroid_error_m.values() if t >= from_s]
    rmse = float(np.sqrt(np.mean(np.square(late)))) if late else None
    return {"formation_tracking_rmse_m": rmse, "formation_tracking_from_s": from_s}


def _running_rmse(errors: dict[int, float]) -> tuple[np.ndarray, np.ndarray]:
    ks = np.array(sorted(errors))
    if ks.size == 0:
        return ks, ks
    e2 = np.array([errors[k] ** 2 for k in ks])
    return ks, np.sqrt(np.cumsum(e2) / np.arange(1, ks.size + 1))


def write_target_plot(plot_dir: Path, series: dict) -> None:
    """plots/target_rmse.png: each agent's running RMSE of the target over iterations beside the centralized KF's
    (the poster's Fig. 2)."""
    if not series:
        return
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    plot_dir.mkdir(parents=True, exist_ok=True)
    fig, ax = plt.subplots(figsize=(7, 3.5))
    for agent, errors in sorted(series["agents"].items()):
        ax.plot(*_running_rmse(errors), label=f"agent {agent}")
    ax.plot(*_running_rmse(series["central"]), "k--", label="centralized KF")
    ax.set_xlabel("iteration")
    ax.set_ylabel("running RMSE of the target [m]")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(plot_dir / "target_rmse.png", dpi=110)
    plt.close(fig)
