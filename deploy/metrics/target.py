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
        for name, into in ((ESTIMATE_SHARE, self.estimates_m), (LOCAL_SHARE, self.local_m), (FINAL_SHARE, self.final_m)):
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


def target_summary(record) -> tuple[dict | None, dict]:
    """(the target keys of the `estimation` block, or None without an estimated target; arrays for the plot).

    target_rmse_m: each agent's x_hat_i(k) as final, once k left its filter's window with every neighbour's
    information for k that came within it (agent.target_tracking); target_rmse_at_fusion_m: as fused at k's own
    tick, what the control used then (equal with no late information)."""
    s = record.plan.scenario
    target = record.target
    if s.target is None or s.estimation.target == "none" or not target.estimates_m:
        return None, {}
    agents = sorted(target.estimates_m)

    def errors(estimates: dict[int, np.ndarray]) -> dict[int, float]:
        return {k: float(np.linalg.norm(x - target.truth_m[k])) for k, x in estimates.items() if k in target.truth_m}

    at_fusion = {i: errors(target.estimates_m[i]) for i in agents}
    # x_hat_i(k) once k left the filter's window (its late information in); a run shorter than the window: at fusion
    per_agent = {i: errors(target.final_m[i]) if target.final_m.get(i) else at_fusion[i] for i in agents}
    local = {i: errors(target.local_m.get(i, {})) for i in agents}
    period_s = max(1, int(round(s.control.rate_hz / s.target.rate_hz))) / s.control.rate_hz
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
