"""The built-in target estimator ([estimation] target = "kcf" | "local_kf"): this robot's Kalman consensus filter
(poster; Olfati-Saber 2007) on its own measurements of the [target] and what its neighbours share of theirs."""

from __future__ import annotations

import numpy as np

from agent.algorithm import Estimator, Observation
from control.kalman_consensus import kcf_node_step, measurement_information

INFO_SHARE = "target_info"             # [k, u (2), U (4, row-major), x_bar (2)] of iteration k: neighbours fuse it
PREVIOUS_INFO_SHARE = "target_info_prev"  # the same of iteration k-1, for a neighbour that is one tick behind
ESTIMATE_SHARE = "target_estimate"     # [k, x_hat (2)]: the recording's per-agent estimate of iteration k
LOCAL_SHARE = "target_local"           # [k, x_hat (2)] of the no-consensus filter on the same measurements
STATE = 2                              # the poster's planar target: x = (x, y), A = I, H_i = I


class _Iteration:
    """One measurement iteration waiting for the neighbours' shares: its k, (u_i, U_i) and the prior x_bar_i."""

    def __init__(self, k: int, u: np.ndarray, big_u: np.ndarray, prior: np.ndarray) -> None:
        self.k, self.u, self.big_u, self.prior = k, u, big_u, prior
        self.wire = [float(k), *u.tolist(), *big_u.ravel().tolist(), *prior.tolist()]


def _info_for(values, k: int):
    for name in (INFO_SHARE, PREVIOUS_INFO_SHARE):
        row = values.get(name)
        if row is not None and len(row) == 1 + STATE + STATE * STATE + STATE and int(row[0]) == k:
            u = np.asarray(row[1:1 + STATE])
            big_u = np.asarray(row[1 + STATE:1 + STATE + STATE * STATE]).reshape(STATE, STATE)
            return u, big_u, np.asarray(row[-STATE:])
    return None


class TargetConsensus(Estimator):
    """x_hat_i of the target, one filter iteration per measurement iteration k.

    At the tick that brings measurement k the robot shares (u_i, U_i) = (R^-1 z_i, R^-1) and its prior x_bar_i
    (zeros when out of range); at the next tick it fuses what arrived of its neighbours' for the same k (a lost
    share drops that neighbour from y_i, S_i and the consensus term for this iteration, as lossy_links does in the
    batch filter) and runs kcf_node_step. consensus = False is the baseline `local_kf`: own measurements only.
    Beside the KCF it runs that baseline on the same measurements (shared as `target_local` for the summary).
    params: consensus (bool), consensus_gain (eps), noise_m (sigma), process_noise (q, m^2/s), period_s (dt between
    iterations: B Q B^T = q dt I, sim.target's random walk), prior_m2 (P(0) = prior_m2 I, x_bar(0) = 0).
    """

    def setup(self) -> None:
        p = self.params
        self._consensus = bool(p["consensus"])
        self._gain = float(p["consensus_gain"]) if self._consensus else 0.0
        sigma, q, dt, prior = (float(p[k]) for k in ("noise_m", "process_noise", "period_s", "prior_m2"))
        if not (sigma > 0 and q >= 0 and dt > 0 and prior > 0 and self._gain >= 0):
            raise ValueError(f"target filter needs noise_m > 0, process_noise >= 0, period_s > 0, prior_m2 > 0, "
                             f"consensus_gain >= 0: got {sigma}, {q}, {dt}, {prior}, {self._gain}")
        self._r = sigma * sigma * np.eye(STATE)
        self._a = np.eye(STATE)
        self._process = dt * q * np.eye(STATE)  # B Q B^T with B = sqrt(dt) I: the random walk's per-iteration step
        self._mean, self._cov = np.zeros(STATE), prior * np.eye(STATE)
        self._local_mean, self._local_cov = np.zeros(STATE), prior * np.eye(STATE)
        self._pending: _Iteration | None = None
        self._pending_step = -1
        self._previous: _Iteration | None = None
        self.estimate_m: np.ndarray | None = None
        self.estimated_k = -1
        self._local_estimate: np.ndarray | None = None

    def estimate(self, obs: Observation) -> Observation:
        if self._pending is not None and obs.step > self._pending_step:
            self._update(obs, self._pending)
            self._previous, self._pending = self._pending, None
        target = obs.target
        if target is not None and target.iteration > max(self.estimated_k, getattr(self._previous, "k", -1)):
            z = None if target.position_m is None else np.asarray(target.position_m[:STATE], dtype=float)
            u, big_u = measurement_information(np.eye(STATE), self._r, z)
            self._pending, self._pending_step = _Iteration(target.iteration, u, big_u, self._mean.copy()), obs.step
        if self.estimate_m is None:
            return obs
        return obs.replace(estimates={**obs.estimates, "target_m": self.estimate_m})

    def _update(self, obs: Observation, own: _Iteration) -> None:
        y, s, priors = own.u.copy(), own.big_u.copy(), []
        if self._consensus:
            for share in obs.shares.values():
                theirs = _info_for(share.values, own.k)
                if theirs is not None:
                    y, s = y + theirs[0], s + theirs[1]
                    priors.append(theirs[2])
        self.estimate_m, self._mean, self._cov = kcf_node_step(own.prior, self._cov, y, s, np.array(priors),
                                                               self._a, self._process, self._gain)
        self._local_estimate, self._local_mean, self._local_cov = kcf_node_step(
            self._local_mean, self._local_cov, own.u, own.big_u, np.zeros((0, STATE)), self._a, self._process, 0.0)
        self.estimated_k = own.k

    def share(self, obs: Observation) -> dict[str, list[float]]:
        out = {}
        if self._pending is not None:
            out[INFO_SHARE] = self._pending.wire
        if self._previous is not None:
            out[PREVIOUS_INFO_SHARE if self._pending is not None else INFO_SHARE] = self._previous.wire
        if self.estimate_m is not None:
            out[ESTIMATE_SHARE] = [float(self.estimated_k), *self.estimate_m.tolist()]
            out[LOCAL_SHARE] = [float(self.estimated_k), *self._local_estimate.tolist()]
        return out
