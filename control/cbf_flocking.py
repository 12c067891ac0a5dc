"""Safe flocking (poster; Ibuki et al. 2020): zeroing-CBF safety filter and per-agent pose-sync QP solved with OSQP."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
from scipy import sparse

from control.so3 import log_so3

OSQP_SETTINGS = {
    "verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, "polishing": True, "max_iter": 50000,
    "adaptive_rho_interval": 25,  # iteration-based rho adaptation: the time-based default can stall on tiny QPs
}


def _positive(name: str, value: float) -> None:
    if not np.isfinite(value) or value <= 0.0:
        raise ValueError(f"{name} must be > 0: got {value!r}")


@dataclass(frozen=True)
class SafetyParams:
    """Zeroing CBF h_ij = ||p_ij||^2 - D_c^2: gain k_c (1/(m s)) and safety distance D_c (m)."""

    barrier_gain: float = 1.0
    safety_distance_m: float = 0.5

    def __post_init__(self) -> None:
        _positive("barrier_gain", self.barrier_gain)
        _positive("safety_distance_m", self.safety_distance_m)


@dataclass(frozen=True)
class FlockingParams:
    """Pose-sync gains k_p (1/(m s)), k_e (1/s), beacon weight (a virtual neighbour at the beacon), the barrier, and the
    slack weights rho_p, rho_e of the cost V^T V + rho_p delta_p^2 + rho_e delta_e^2. The poster has rho = 1; then the
    attitude rate falls off as ||sum log R_ij||^3 near consensus, so rho_e defaults to 1e4 (nearly a hard constraint)."""

    position_gain: float = 0.5
    attitude_gain: float = 0.5
    beacon_weight: float = 1.0
    safety: SafetyParams = SafetyParams()
    position_slack_weight: float = 1.0
    attitude_slack_weight: float = 1e4

    def __post_init__(self) -> None:
        _positive("position_gain", self.position_gain)
        _positive("attitude_gain", self.attitude_gain)
        _positive("position_slack_weight", self.position_slack_weight)
        _positive("attitude_slack_weight", self.attitude_slack_weight)
        if not np.isfinite(self.beacon_weight) or self.beacon_weight < 0.0:
            raise ValueError(f"beacon_weight must be >= 0: got {self.beacon_weight!r}")


def barrier_constraints(relative_positions_m: np.ndarray, params: SafetyParams) -> tuple[np.ndarray, np.ndarray]:
    """R^{K x 3} -> (G, h): rows of p_ij^T v <= k_c (||p_ij||^2 - D_c^2), the zeroing-CBF condition of the poster."""
    p = np.asarray(relative_positions_m, dtype=float).reshape(-1, 3)
    margin = np.sum(p * p, axis=1) - params.safety_distance_m**2
    return p, params.barrier_gain * margin


def _solve_qp(p_matrix: np.ndarray, q: np.ndarray, a_matrix: np.ndarray, upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    solver = osqp.OSQP()
    solver.setup(
        P=sparse.csc_matrix(np.triu(p_matrix)), q=q, A=sparse.csc_matrix(a_matrix), l=lower, u=upper, **OSQP_SETTINGS
    )
    result = solver.solve(raise_error=False)
    if result.info.status not in ("solved", "solved inaccurate"):
        raise ValueError(f"OSQP could not solve the safety QP: {result.info.status}")
    return np.asarray(result.x)


def cbf_safety_filter(
    nominal_velocity_mps: np.ndarray, relative_positions_m: np.ndarray, params: SafetyParams
) -> np.ndarray:
    """R^3 x R^{K x 3} -> R^3: argmin ||v - v_nom||^2 s.t. p_ij^T v <= k_c (||p_ij||^2 - D_c^2) for every neighbour (OSQP).

    p_ij = p_j - p_i in the frame of v. The nominal velocity is returned unchanged when it already satisfies
    every constraint, so a filter with no active constraint is the identity.
    """
    nominal = np.asarray(nominal_velocity_mps, dtype=float).reshape(3)
    g, h = barrier_constraints(relative_positions_m, params)
    if g.shape[0] == 0 or np.all(g @ nominal <= h):
        return nominal.copy()
    return _solve_qp(2.0 * np.eye(3), -2.0 * nominal, g, h, np.full(len(h), -np.inf))


def pose_sync_qp(
    relative_positions_m: np.ndarray,
    relative_rotations: np.ndarray,
    nearby_positions_m: np.ndarray,
    params: FlockingParams,
    beacon_position_m: np.ndarray | None = None,
    desired_relative_positions_m: np.ndarray | None = None,
) -> np.ndarray:
    """R^{K x 3} x SO(3)^K x R^{M x 3} -> R^6: V* = argmin_{V, delta >= 0} V^T V + rho_p delta_p^2 + rho_e delta_e^2 (poster; Ibuki 2020).

    All vectors are in agent i's body frame: p_ij (K x 3) to the sync neighbours, R_ij = e^{xi theta_ij} their relative
    attitudes, nearby p_ij (M x 3) for collision avoidance. Constraints: p_ij^T v <= k_c (||p_ij||^2 - D_c^2) for the
    nearby agents; sum p_ij^T v >= k_p ||sum p_ij||^2 - delta; sum log(R_ij)^T w >= k_e ||sum log(R_ij)||^2 - delta.
    The beacon (body frame) enters the position sum as a virtual neighbour with weight beacon_weight; desired offsets
    p*_ij, when given, replace p_ij by p_ij - p*_ij in the sum (a formation rather than a rendezvous).
    delta has one component per sync constraint: with the poster's scalar delta,
    the slack a collision-limited position step needs would also switch off attitude synchronisation.
    Returns V = [v; w] (m/s, rad/s).
    """
    p = np.asarray(relative_positions_m, dtype=float).reshape(-1, 3)
    position_sum = np.sum(p, axis=0)
    if desired_relative_positions_m is not None:
        position_sum = position_sum - np.sum(np.asarray(desired_relative_positions_m, dtype=float).reshape(-1, 3), axis=0)
    if beacon_position_m is not None:
        position_sum = position_sum + params.beacon_weight * np.asarray(beacon_position_m, dtype=float).reshape(3)
    rotations = np.asarray(relative_rotations, dtype=float).reshape(-1, 3, 3)
    attitude_sum = np.sum(log_so3(rotations), axis=0) if len(rotations) else np.zeros(3)
    g, h = barrier_constraints(nearby_positions_m, params.safety)
    # The QP separates: w and delta_e appear only in the attitude constraint, solved in closed form below.
    # OSQP solves the translational part over [v (3), delta_p].
    rows = [np.concatenate([row, [0.0]]) for row in g]
    upper = list(h)
    rows.append(np.concatenate([-position_sum, [-1.0]]))
    upper.append(-params.position_gain * float(position_sum @ position_sum))
    rows.append(np.array([0.0, 0.0, 0.0, 1.0]))
    upper.append(np.inf)
    lower = np.full(len(rows), -np.inf)
    lower[-1] = 0.0
    hessian = 2.0 * np.diag([1.0, 1.0, 1.0, params.position_slack_weight])
    translational = _solve_qp(hessian, np.zeros(4), np.array(rows), np.array(upper), lower)[:3]
    return np.concatenate([translational, attitude_sync_rate(attitude_sum, params)])


def attitude_sync_rate(attitude_sum: np.ndarray, params: FlockingParams) -> np.ndarray:
    """R^3 -> R^3: argmin_{w, delta >= 0} ||w||^2 + rho delta^2 s.t. s^T w >= k_e ||s||^2 - delta, s = sum log(R_ij)^vee.

    Closed form: w = rho k_e ||s||^2 / (1 + rho ||s||^2) s, which tends to k_e s as rho grows.
    """
    s = np.asarray(attitude_sum, dtype=float).reshape(3)
    norm_sq = float(s @ s)
    rho = params.attitude_slack_weight
    return (rho * params.attitude_gain * norm_sq / (1.0 + rho * norm_sq)) * s


def beacon_velocity(position_m: np.ndarray, beacon_m: np.ndarray, gain: float, max_speed_mps: float) -> np.ndarray:
    """R^3 x R^3 -> R^3: nominal beacon following v = k (b - p), capped at max_speed (wrap with cbf_safety_filter)."""
    _positive("gain", gain)
    _positive("max_speed_mps", max_speed_mps)
    velocity = gain * (np.asarray(beacon_m, dtype=float) - np.asarray(position_m, dtype=float))
    speed = np.linalg.norm(velocity)
    return velocity if speed <= max_speed_mps else velocity * (max_speed_mps / speed)
