"""Object controller's lower half: displacement MPC (thesis eq. 4.15-4.18), velocity controller (4.19-4.21), watchdog
(§4.4.1), and the cascaded carrying controller.

The cascade is the thesis' centralized formation brain (Fig. 4.1.1 and 4.2.1): formation pose estimator (eq. 4.1-4.2),
fixed geometry (4.4-4.7), bases velocity MPC (4.8-4.10), navigation MPC (4.11-4.13), displacement MPC (4.15-4.18)
and the velocity controller (4.19-4.21), with the start procedure of §4.3. Pure maths: time is passed in.
"""

from __future__ import annotations

import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from control.carry_geometry import (base_pose_targets,
                                    formation_pose, gma, rotation_z)
from control.carry_mpc import (BasesMPCParams, BasesVelocityMPC, LeastSquaresMPC, MPCSolution, NavigationMPC,
                               NavigationMPCParams, SolverOptions, check_mpc_params, integrator_rollout)


# ---- displacement MPC with grasp matrix, eq. 4.15-4.18 -----------------------------------------------------------

@dataclass(frozen=True)
class DisplacementMPCParams:
    """Thesis eq. 4.15-4.16: N = 4, dt = 0.01 s, Q, R (6 entries), object v_max [m/s], w_max [rad/s], arm v_max."""

    horizon: int = 4
    dt_s: float = 0.01
    q: tuple[float, ...] = (8.0, 8.0, 8.0, 2.0, 2.0, 2.0)
    r: tuple[float, ...] = (0.5, 0.5, 0.5, 4.0, 4.0, 4.0)
    v_max_mps: float = 0.3
    w_max_radps: float = 0.1
    arm_v_max_mps: float = 0.3
    solver: SolverOptions = field(default_factory=lambda: SolverOptions(route="qp"))

    def __post_init__(self) -> None:
        check_mpc_params(self, 6, ("dt_s", "v_max_mps", "w_max_radps", "arm_v_max_mps"))


class DisplacementMPC:
    """(x = [delta_x, delta_y, z, phi, psi, delta_theta], x^d, G, base headings) -> object twist [v, omega], eq. 4.15.

    Model x' = u (A = 0, B = I_6, eq. 4.16) with RK4 over dt; bounds |v|_inf <= v_max, |omega|_inf <= w_max and, for
    every arm i and step, |R_{Bi-W}(v + omega x G^i)|_inf <= arm v_max (eq. 4.17-4.18), with G^i the grasp points in
    world axes. Every constraint is linear in u, so the problem is a QP.
    """

    def __init__(self, params: DisplacementMPCParams = DisplacementMPCParams(), n_arms: int = 3) -> None:
        self.params = params
        self.n_arms = n_arms
        n = params.horizon
        sq, sr = np.sqrt(params.q), np.sqrt(params.r)

        def residuals(u, x, p):
            ref = p[6:12].T
            out = []
            for k in range(1, n + 1):
                out.append(((x[k, :] - ref) * sq.reshape(1, 6)).T)
                out.append((u[k - 1, :] * sr.reshape(1, 6)).T)
            return ca.vertcat(*out)

        def linear(u, p):
            rows = []
            for k in range(n):
                v, w = u[k, :3].T, u[k, 3:].T
                for i in range(n_arms):
                    g_i = p[12 + 3 * i: 15 + 3 * i]
                    theta = p[12 + 3 * n_arms + i]
                    vw = v + ca.cross(w, g_i)
                    c, s = ca.cos(theta), ca.sin(theta)
                    rows.append(ca.vertcat(c * vw[0] + s * vw[1], -s * vw[0] + c * vw[1], vw[2]))
            return ca.vertcat(*rows)

        bound = np.array([params.v_max_mps] * 3 + [params.w_max_radps] * 3)
        self._mpc = LeastSquaresMPC(
            horizon=n, n_state=6, n_input=6, n_param=12 + 4 * n_arms, rollout=integrator_rollout(6, params.dt_s),
            residuals=residuals, linear=linear, input_bound=bound,
            linear_bound=np.full(3, params.arm_v_max_mps), options=params.solver, affine=True)

    def reset(self) -> None:
        self._mpc.reset()

    def solve(self, x: np.ndarray, x_target: np.ndarray, grasp_world_m: np.ndarray, theta_bases_rad: np.ndarray,
              warm_start: bool = True) -> MPCSolution:
        """Solve one step; solution.first_input is the object's desired world twist [v (3) m/s, omega (3) rad/s]."""
        g = np.asarray(grasp_world_m, dtype=float)
        if g.shape != (self.n_arms, 3):
            raise ValueError(f"grasp_world_m must be ({self.n_arms}, 3): got shape {g.shape}")
        p = np.concatenate([np.asarray(x, float)[:6], np.asarray(x_target, float)[:6], g.ravel(),
                            np.asarray(theta_bases_rad, float)[:self.n_arms]])
        return self._mpc.solve_parameters(p, warm_start)


def arm_position_step(x_desired_m: np.ndarray, v_arm_mps: np.ndarray, dt_s: float) -> np.ndarray:
    """(x_i^d(k), v_arm-i^d(k), dt) -> x_i*(k) = x_i^d(k) + v_arm-i^d(k) dt, thesis eq. 4.19 (on the desired)."""
    return np.asarray(x_desired_m, dtype=float) + np.asarray(v_arm_mps, dtype=float) * dt_s


def joint_reference(q: np.ndarray, x_actual_m: np.ndarray, x_star_m: np.ndarray, jacobian: np.ndarray) -> np.ndarray:
    """(q, x_i, x_i*, J_A) -> q_i^d = q_i + J_A^+ (x_i* - x_i), thesis eq. 4.21.

    x_i* already contains v dt (eq. 4.19), so the thesis' trailing dt is folded in. For the simulated arm of three
    prismatic joints along the base axes J_A = I and q^d = q + (x* - x).
    """
    return np.asarray(q, float) + np.linalg.pinv(np.asarray(jacobian, float)) @ (np.asarray(x_star_m, float)
                                                                                  - np.asarray(x_actual_m, float))


def limit_arm_targets(targets_m: np.ndarray, measured_m: np.ndarray, max_offset_m: float) -> np.ndarray:
    """(n,3) EE set-points, (n,3) measured EEs -> set-points within max_offset_m (2-norm) of the measured ones.

    A safety filter applied last: it bounds the servo force an arm can put on the grasp (kp * max_offset) when the
    data behind a set-point is stale or jumps, so the grippers are not torn off the object.
    """
    targets = np.asarray(targets_m, dtype=float)
    measured = np.asarray(measured_m, dtype=float)
    offset = targets - measured
    norm = np.linalg.norm(offset, axis=1, keepdims=True)
    scale = np.minimum(1.0, max_offset_m / np.maximum(norm, 1e-12))
    return measured + offset * scale


@dataclass(frozen=True)
class InputWatchdog:
    """§4.4.1: an input older than timeout_s stops the controller that uses it.

    The thesis' bound is 0.5 s; the default trips at 0.4 s so that, with one control period to act,
    every robot is stopped (not merely told to stop) within 0.5 s of a data cut.
    """

    timeout_s: float = 0.4

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise ValueError(f"timeout_s must be > 0: got {self.timeout_s}")

    def fresh(self, now_s: float, stamps_s) -> bool:
        """True when every stamp is at most timeout_s old at now_s."""
        return bool(np.all(now_s - np.asarray(stamps_s, dtype=float) <= self.timeout_s))


class Phase(enum.Enum):
    """Start procedure of §4.3 then carrying (the thesis' transport phase); STOPPED is the watchdog state."""

    APPROACH = "approach"
    GRASP = "grasp"
    LIFT = "lift"
    CARRY = "carry"


@dataclass(frozen=True)
class CarryParams:
    """Formation geometry and the cascade's rates and tolerances (SI units).

    side_m is the triangle side L (d = L / sqrt(3), eq. 4.4); grasp_points_m are the nominal G^i in the object frame
    (the cascade replaces them with the measured grasp points when the grippers have closed, §4.2.2);
    arm_home_m the arms' predefined configuration (EE in base frame); object_height_m the z^d of §4.2.2.
    """

    side_m: float = 0.9
    grasp_points_m: tuple = ()
    arm_home_m: tuple[float, float, float] = (0.3, 0.0, 0.4)
    object_height_m: float = 0.45
    lift_tolerance_m: float = 0.005
    approach_tolerance_m: float = 0.01
    approach_tolerance_rad: float = 0.03
    grasp_settle_s: float = 0.5
    windup_m: float = 0.02
    windup_rad: float = 0.05
    arm_offset_max_m: float = 0.015
    outer_period_s: float = 0.1
    inner_period_s: float = 0.01
    bases: BasesMPCParams = field(default_factory=BasesMPCParams)
    navigation: NavigationMPCParams = field(default_factory=NavigationMPCParams)
    displacement: DisplacementMPCParams = field(default_factory=DisplacementMPCParams)
    watchdog: InputWatchdog = field(default_factory=InputWatchdog)

    def __post_init__(self) -> None:
        for name in ("side_m", "object_height_m", "windup_m", "windup_rad", "arm_offset_max_m", "lift_tolerance_m",
                     "approach_tolerance_m",
                     "approach_tolerance_rad", "outer_period_s", "inner_period_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0: got {getattr(self, name)}")
        if self.grasp_settle_s < 0:
            raise ValueError(f"grasp_settle_s must be >= 0: got {self.grasp_settle_s}")
        if len(self.grasp_points_m) != 3 or any(len(g) != 3 for g in self.grasp_points_m):
            raise ValueError(f"grasp_points_m must be three (x, y, z) points: got {self.grasp_points_m}")
        ratio = self.outer_period_s / self.inner_period_s
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ValueError(f"outer_period_s must be a multiple of inner_period_s: got {self.outer_period_s}, "
                             f"{self.inner_period_s}")

    @property
    def distance_m(self) -> float:
        return self.side_m / math.sqrt(3.0)


@dataclass(frozen=True)
class CarryMeasurement:
    """What the motion-capture system and the arms report (world frame, ENU): poses and their time stamps."""

    base_poses: np.ndarray          # (3, 3) x [m], y [m], theta [rad]
    object_position_m: np.ndarray   # (3,)
    object_rpy_rad: np.ndarray      # (3,) roll, pitch, yaw
    arm_ee_in_base_m: np.ndarray    # (3, 3) each EE in its base frame
    stamps_s: np.ndarray            # (4,) time of the last sample per source: base 0, 1, 2, object
    operator_contact: bool = False  # the operator holds the box (§5.9): arms comply, object controller paused


@dataclass(frozen=True)
class CarryCommand:
    """One tick's outputs: body-frame base velocities (3, 3), arm EE targets in base frames (3, 3), gripper, phase."""

    base_velocity_body: np.ndarray
    arm_targets_in_base_m: np.ndarray
    close_grippers: bool
    phase: Phase
    stopped: bool
    displacement_target: np.ndarray  # (3,) delta^d in use, world frame
    formation_pose: np.ndarray       # (3,) estimate used this tick


class CarryCascade:
    """The centralized formation brain: step(measurement, now_s, reference) -> CarryCommand, every inner period.

    reference(t_s) -> (3,) formation pose [x, y, theta] at carrying time t_s (None: the operator steers, delta^d = 0,
    as in §5.9); with reference_preview the navigation MPC sees it at every step of its horizon, else the current
    value held. The outer loop (bases and navigation MPCs) runs every outer_period_s; the displacement MPC and the
    velocity controller every inner_period_s. Any input older than the watchdog timeout stops every robot (§4.4.1:
    the cascade halts when its top stops); fresh data resumes from the held set-points.
    """

    def __init__(self, params: CarryParams, reference_preview: bool = True) -> None:
        self.params = params
        self.reference_preview = reference_preview
        self.bases = [BasesVelocityMPC(params.bases) for _ in range(3)]
        self.navigation = NavigationMPC(params.navigation)
        self.displacement = DisplacementMPC(params.displacement)
        self.grasp = np.asarray(params.grasp_points_m, dtype=float)
        self.phase = Phase.APPROACH
        self.carry_start_s: float | None = None
        self._phase_since_s: float | None = None
        self._tick = 0
        self._outer_every = int(round(params.outer_period_s / params.inner_period_s))
        self._base_cmd = np.zeros((3, 3))
        self._delta_d = np.zeros(3)
        self._arm_desired = np.tile(np.asarray(params.arm_home_m, float), (3, 1))
        self.obstacles: list[tuple[float, float, float]] = []
        self._rho: np.ndarray | None = None
        self._approach_done = False

    def _outer(self, meas: CarryMeasurement, pose_f: np.ndarray, now_s: float, reference) -> None:
        p = self.params
        theta_obj = float(meas.object_rpy_rad[2])
        targets = base_pose_targets(meas.object_position_m[:2], theta_obj, meas.base_poses[:, 2], p.distance_m)
        for i in range(3):
            sol = self.bases[i].solve(meas.base_poses[i], targets[i], meas.object_position_m[:2], p.distance_m)
            self._base_cmd[i] = sol.first_input
        if self.phase is Phase.CARRY and reference is not None and not meas.operator_contact:
            t = now_s - self.carry_start_s
            nav = p.navigation
            if self.reference_preview:
                preview = np.array([reference(t + (k + 1) * nav.dt_s) for k in range(nav.horizon)], dtype=float)
            else:
                preview = np.tile(np.asarray(reference(t), dtype=float), (nav.horizon, 1))
            preview[:, 2] = pose_f[2] + gma(preview[:, 2] - pose_f[2])
            self._delta_d = self.navigation.solve(pose_f, preview, self.obstacles).first_input
        else:
            self._delta_d = np.zeros(3)
        self._approach_done = bool(
            np.all(np.linalg.norm(meas.base_poses[:, :2] - targets[:, :2], axis=1) < p.approach_tolerance_m)
            and np.all(np.abs(gma(meas.base_poses[:, 2] - targets[:, 2])) < p.approach_tolerance_rad))

    def _advance_phase(self, meas: CarryMeasurement, now_s: float) -> None:
        p = self.params
        if self._phase_since_s is None:
            self._phase_since_s = now_s
        if self.phase is Phase.APPROACH and self._approach_done:
            self.phase, self._phase_since_s = Phase.GRASP, now_s
        elif self.phase is Phase.GRASP and now_s - self._phase_since_s >= p.grasp_settle_s:
            self.phase, self._phase_since_s = Phase.LIFT, now_s
        elif self.phase is Phase.LIFT and abs(meas.object_position_m[2] - p.object_height_m) < p.lift_tolerance_m:
            self.phase, self._phase_since_s = Phase.CARRY, now_s
            self.carry_start_s = now_s

    @staticmethod
    def _object_rotation(rpy: np.ndarray) -> np.ndarray:
        roll, pitch, yaw = (float(v) for v in rpy)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
        ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
        return rotation_z(yaw) @ ry @ rx

    def _ee_world(self, meas: CarryMeasurement) -> np.ndarray:
        return np.stack([np.r_[meas.base_poses[i, :2], 0.0] + rotation_z(meas.base_poses[i, 2])
                         @ meas.arm_ee_in_base_m[i] for i in range(3)])

    def _relative_pose(self, meas: CarryMeasurement, pose_f: np.ndarray) -> np.ndarray:
        """Object pose in the formation frame: [x, y] (formation axes), z, roll, pitch, yaw - theta_f."""
        rel = rotation_z(pose_f[2])[:2, :2].T @ (meas.object_position_m[:2] - pose_f[:2])
        return np.array([rel[0], rel[1], meas.object_position_m[2], meas.object_rpy_rad[0], meas.object_rpy_rad[1],
                         gma(meas.object_rpy_rad[2] - pose_f[2])])

    def _inner(self, meas: CarryMeasurement, pose_f: np.ndarray) -> None:
        """Displacement MPC (eq. 4.15) then the velocity controller (eq. 4.17-4.19, rigid form) -> arm targets.

        Eq. 4.19 integrates each arm's set-point in its own (turning) base frame, which bends the grasp triangle
        while the bases rotate; here the object's desired pose relative to the formation integrates the MPC twist
        (bounded to windup of the measured pose) and each arm's set-point is that pose through the grasp matrix
        G (measured once at grasp, as in §4.2.2): to first order the same as eq. 4.17 + 4.19, with no internal force.
        """
        p = self.params
        actual = self._relative_pose(meas, pose_f)
        if self._rho is None:
            rot = self._object_rotation(meas.object_rpy_rad)
            self.grasp = (self._ee_world(meas) - meas.object_position_m) @ rot  # G^i in the object frame
            self._rho = actual.copy()
        if meas.operator_contact:
            # the operator holds the box: the arms comply in the plane and keep height and tilt (§5.9)
            self._rho[[0, 1, 5]] = actual[[0, 1, 5]]
        else:
            x = np.array([meas.object_position_m[0] - pose_f[0], meas.object_position_m[1] - pose_f[1],
                          meas.object_position_m[2], meas.object_rpy_rad[0], meas.object_rpy_rad[1], actual[5]])
            x_d = np.array([self._delta_d[0], self._delta_d[1], p.object_height_m, 0.0, 0.0, self._delta_d[2]])
            grasp_world = self.grasp @ self._object_rotation(meas.object_rpy_rad).T
            twist = self.displacement.solve(x, x_d, grasp_world, meas.base_poses[:, 2]).first_input
            dt = p.inner_period_s
            self._rho[:2] += rotation_z(pose_f[2])[:2, :2].T @ twist[:2] * dt
            self._rho[2:5] += twist[2:5] * dt
            self._rho[5] += twist[5] * dt
            lim = np.array([p.windup_m] * 3 + [p.windup_rad] * 3)
            self._rho = actual + np.clip(self._rho - actual, -lim, lim)
        rot_f = rotation_z(pose_f[2])
        p_d = np.r_[pose_f[:2] + rot_f[:2, :2] @ self._rho[:2], self._rho[2]]
        r_d = self._object_rotation([self._rho[3], self._rho[4], pose_f[2] + self._rho[5]])
        ee_world = p_d + self.grasp @ r_d.T
        targets = np.stack([rotation_z(meas.base_poses[i, 2]).T @ (ee_world[i] - np.r_[meas.base_poses[i, :2], 0.0])
                            for i in range(3)])
        self._arm_desired = limit_arm_targets(targets, meas.arm_ee_in_base_m, p.arm_offset_max_m)

    def step(self, meas: CarryMeasurement, now_s: float,
             reference: Callable[[float], np.ndarray] | None = None) -> CarryCommand:
        p = self.params
        centre, theta_f = formation_pose(meas.base_poses[:, :2])
        pose_f = np.array([centre[0], centre[1], theta_f])
        if not p.watchdog.fresh(now_s, meas.stamps_s):
            self._tick = 0  # run the outer loop as soon as data is back
            for mpc in (*self.bases, self.navigation, self.displacement):
                mpc.reset()
            return CarryCommand(np.zeros((3, 3)), self._arm_desired.copy(), self.phase is not Phase.APPROACH,
                                self.phase, True, np.zeros(3), pose_f)
        if self._tick % self._outer_every == 0:
            self._outer(meas, pose_f, now_s, reference)
            self._advance_phase(meas, now_s)
        self._tick += 1
        if self.phase in (Phase.LIFT, Phase.CARRY):
            self._inner(meas, pose_f)
        base_cmd = self._base_cmd if self.phase in (Phase.APPROACH, Phase.CARRY) else np.zeros((3, 3))
        return CarryCommand(base_cmd.copy(), self._arm_desired.copy(), self.phase is not Phase.APPROACH,
                            self.phase, False, self._delta_d.copy(), pose_f)
