"""CasADi least-squares MPC engine and two of the thesis' MPCs: bases velocity (eq. 4.8-4.10), navigation (4.11-4.13).

The displacement MPC (eq. 4.15-4.18) uses the same engine and lives with the velocity controller it feeds, in
``control/carry_velocity.py``.

Each MPC is a least-squares problem over the stacked inputs U (single shooting, RK4 rollout of eq. 2.16-2.17):
    min_U  sum_k ||r_k(U, p)||^2   s.t.  lbu <= U <= ubu,  lbg <= A(p) U <= ubg
and is solved by one of two routes, picked per problem by measurement (``deploy/bench/mpc.py``):
- ``"ipopt"``: the full nonlinear program through ``casadi.nlpsol``, warm-started from the shifted previous solution;
- ``"qp"``: Gauss-Newton sequential QP through CasADi's conic interface (``casadi.conic``, OSQP or qpOASES),
  linearising the residuals at the shifted previous solution. Where the residuals are affine in U (navigation
  without obstacles, displacement) one QP is the exact solution; otherwise ``qp_iterations`` QPs are taken.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from control.carry_geometry import rk4_step

ROUTES = ("ipopt", "qp")
QP_SOLVERS = ("osqp", "qpoases")


def _check_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be > 0: got {value!r}")


def _check_weights(name: str, values: tuple, size: int) -> None:
    if len(values) != size:
        raise ValueError(f"{name} must have {size} diagonal entries: got {len(values)}")
    if not all(math.isfinite(v) and v > 0 for v in values):
        raise ValueError(f"{name} entries must be > 0: got {values}")


def check_mpc_params(params, n: int, positive: tuple[str, ...], nonnegative: tuple[str, ...] = ()) -> None:
    """Shared checks: horizon >= 1, Q and R with n positive entries, named fields > 0 or >= 0."""
    if params.horizon < 1:
        raise ValueError(f"horizon must be >= 1: got {params.horizon}")
    _check_weights("q", params.q, n)
    _check_weights("r", params.r, n)
    for name in positive:
        _check_positive(name, getattr(params, name))
    for name in nonnegative:
        if not getattr(params, name) >= 0:
            raise ValueError(f"{name} must be >= 0: got {getattr(params, name)}")


@dataclass(frozen=True)
class SolverOptions:
    """Which route solves an MPC, and its knobs: route 'ipopt' | 'qp'; qp_solver 'osqp' | 'qpoases'."""

    route: str = "qp"
    qp_solver: str = "osqp"
    qp_iterations: int = 2
    ipopt_max_iter: int = 60
    ipopt_tol: float = 1e-6

    def __post_init__(self) -> None:
        if self.route not in ROUTES:
            raise ValueError(f"route must be one of {ROUTES}: got {self.route!r}")
        if self.qp_solver not in QP_SOLVERS:
            raise ValueError(f"qp_solver must be one of {QP_SOLVERS}: got {self.qp_solver!r}")
        if self.qp_iterations < 1:
            raise ValueError(f"qp_iterations must be >= 1: got {self.qp_iterations}")
        if self.ipopt_max_iter < 1:
            raise ValueError(f"ipopt_max_iter must be >= 1: got {self.ipopt_max_iter}")
        _check_positive("ipopt_tol", self.ipopt_tol)


@dataclass(frozen=True)
class MPCSolution:
    """One receding-horizon solve: inputs (N, m), predicted states (N+1, n), cost, QP/NLP iterations, success."""

    inputs: np.ndarray
    states: np.ndarray
    cost: float
    iterations: int
    success: bool

    @property
    def first_input(self) -> np.ndarray:
        return self.inputs[0]


class LeastSquaresMPC:
    """A single-shooting least-squares MPC with box-bounded inputs and parameter-dependent linear constraints.

    rollout(U (N, m), p) -> X (N+1, n) CasADi expressions; residuals(U, X, p) -> vector expression;
    linear(U, p) -> vector expression (linear in U) or None. Bounds per step: input_bounds (m,), linear_bounds (r,).
    Holds its warm start (the previous solution); reset() forgets it.
    """

    def __init__(self, *, horizon: int, n_state: int, n_input: int, n_param: int, rollout, residuals, linear,
                 input_bound: np.ndarray, linear_bound: np.ndarray | None, options: SolverOptions,
                 affine: bool) -> None:
        self.horizon, self.n_state, self.n_input = horizon, n_state, n_input
        self.options = options
        self.affine = affine
        z = ca.SX.sym("U", horizon * n_input)
        p = ca.SX.sym("p", n_param)
        u = ca.reshape(z, n_input, horizon).T  # (N, m), row k = u_k
        x = rollout(u, p)
        r = residuals(u, x, p)
        g = linear(u, p) if linear is not None else ca.SX(0, 1)
        self._n_g = int(g.shape[0])
        self._ubz = np.tile(np.asarray(input_bound, dtype=float), horizon)
        self._lbz = -self._ubz
        if self._n_g:
            per_step = np.asarray(linear_bound, dtype=float)
            self._ubg = np.tile(per_step, self._n_g // len(per_step))
            self._lbg = -self._ubg
        else:
            self._ubg = self._lbg = np.zeros(0)
        self._rollout = ca.Function("rollout", [z, p], [ca.reshape(x.T, -1, 1)])
        self._cost = ca.Function("cost", [z, p], [ca.sumsqr(r)])
        self._z_prev: np.ndarray | None = None
        self._lam_x = self._lam_g = None
        if options.route == "ipopt":
            nlp = {"x": z, "p": p, "f": ca.sumsqr(r), "g": g}
            self._nlp = ca.nlpsol("mpc", "ipopt", nlp, {
                "print_time": False, "ipopt.print_level": 0, "ipopt.sb": "yes",
                "ipopt.max_iter": options.ipopt_max_iter, "ipopt.tol": options.ipopt_tol,
                "ipopt.warm_start_init_point": "yes", "ipopt.mu_init": 1e-3,
                "ipopt.warm_start_bound_push": 1e-6, "ipopt.warm_start_mult_bound_push": 1e-6,
            })
        else:
            jac = ca.jacobian(r, z)
            a = ca.jacobian(g, z) if self._n_g else ca.SX(0, z.shape[0])
            self._linearise = ca.Function("lin", [z, p], [r, jac, g, a])
            h_sp = ca.Sparsity.dense(z.shape[0], z.shape[0])
            a_sp = ca.DM(a.sparsity(), 1).sparsity() if self._n_g else ca.Sparsity(0, z.shape[0])
            qp_opts = ({"osqp": {"verbose": False, "eps_abs": 1e-7, "eps_rel": 1e-7, "polish": False,
                                 "max_iter": 4000}, "warm_start_primal": True, "error_on_fail": False}
                       if options.qp_solver == "osqp" else
                       {"printLevel": "none", "error_on_fail": False, "sparse": False})
            self._qp = ca.conic("mpc_qp", options.qp_solver, {"h": h_sp, "a": a_sp}, qp_opts)
            self._n_z = int(z.shape[0])

    def reset(self) -> None:
        """Forget the warm start."""
        self._z_prev = None
        self._lam_x = self._lam_g = None

    def _initial_guess(self) -> np.ndarray:
        if self._z_prev is None:
            return np.zeros(self.horizon * self.n_input)
        shifted = np.concatenate([self._z_prev[self.n_input:], self._z_prev[-self.n_input:]])
        return np.clip(shifted, self._lbz, self._ubz)

    def solve_parameters(self, p: np.ndarray, warm_start: bool = True) -> MPCSolution:
        """Solve for the packed parameter vector p (see each MPC's pack); warm-started unless warm_start=False."""
        if not warm_start:
            self.reset()
        z0 = self._initial_guess()
        if self.options.route == "ipopt":
            args = {"x0": z0, "p": p, "lbx": self._lbz, "ubx": self._ubz}
            if self._n_g:
                args.update(lbg=self._lbg, ubg=self._ubg)
            if self._lam_x is not None:
                args.update(lam_x0=self._lam_x, lam_g0=self._lam_g)
            out = self._nlp(**args)
            z = np.asarray(out["x"]).ravel()
            stats = self._nlp.stats()
            success = bool(stats.get("success", False)) or stats.get("return_status") == "Maximum_Iterations_Exceeded"
            iterations = int(stats.get("iter_count", 0))
            self._lam_x, self._lam_g = np.asarray(out["lam_x"]).ravel(), np.asarray(out["lam_g"]).ravel()
        else:
            z = z0.copy()
            iterations, success = 0, True
            steps = 1 if self.affine else self.options.qp_iterations
            for _ in range(steps):
                r, jac, g, a = self._linearise(z, p)
                jac = np.asarray(jac)
                h = 2.0 * jac.T @ jac + 1e-9 * np.eye(self._n_z)
                grad = 2.0 * jac.T @ np.asarray(r).ravel()
                args = {"h": h, "g": grad, "lbx": self._lbz - z, "ubx": self._ubz - z, "x0": np.zeros(self._n_z)}
                if self._n_g:
                    gz = np.asarray(g).ravel()
                    args.update(a=a, lba=self._lbg - gz, uba=self._ubg - gz)
                out = self._qp(**args)
                success = success and bool(self._qp.stats().get("success", True))
                z = np.clip(z + np.asarray(out["x"]).ravel(), self._lbz, self._ubz)
                iterations += 1
        self._z_prev = z
        states = np.asarray(self._rollout(z, p)).reshape(self.horizon + 1, self.n_state)
        return MPCSolution(inputs=z.reshape(self.horizon, self.n_input), states=states,
                           cost=float(self._cost(z, p)), iterations=iterations, success=success)


def integrator_rollout(n: int, dt_s: float):
    """x' = u (A = 0, B = I) discretised with RK4 (eq. 2.17 gives x(k+1) = x(k) + dt u(k)); x0 = p[:n]."""
    def rollout(u, p):
        x = [p[:n].T]
        for k in range(u.shape[0]):
            x.append(rk4_step(lambda xs, us: us, x[-1], u[k, :], dt_s))
        return ca.vertcat(*x)
    return rollout


# ---- bases velocity MPC, eq. 4.8-4.10 -----------------------------------------------------------------------------

@dataclass(frozen=True)
class BasesMPCParams:
    """Thesis eq. 4.8-4.10: N = 4, dt = 0.1 s, Q, R, v_max [m/s] per body axis, w_max [rad/s], J* weight Q_d.

    The thesis gives no value for Q_d; 2000 (the position weight) is ours.
    """

    horizon: int = 4
    dt_s: float = 0.1
    q: tuple[float, float, float] = (2000.0, 2000.0, 1000.0)
    r: tuple[float, float, float] = (200.0, 200.0, 100.0)
    v_max_mps: float = 0.1
    w_max_radps: float = 0.4
    q_distance: float = 2000.0
    solver: SolverOptions = field(default_factory=lambda: SolverOptions(route="qp", qp_iterations=2))

    def __post_init__(self) -> None:
        check_mpc_params(self, 3, ("dt_s", "v_max_mps", "w_max_radps"), ("q_distance",))


class BasesVelocityMPC:
    """(x_base = [p, theta], x_base^d, p_box, d) -> body velocity [v_x, v_y, omega], thesis eq. 4.8-4.10.

    Model x' = R_{W-Bi}(theta) u (eq. 4.9, nonlinear in theta) with RK4 over dt; cost
    sum_k (x_k - x^d)' Q (x_k - x^d) + u_k' R u_k + Q_d (||p_k - p_box|| - d)^2 (J*, eq. 4.10);
    bounds |u_xy|_inf <= v_max, |omega| <= w_max. theta^d should already be unwrapped next to theta (eq. 4.7).
    """

    N_PARAM = 3 + 3 + 2 + 1

    def __init__(self, params: BasesMPCParams = BasesMPCParams()) -> None:
        self.params = params
        dt = params.dt_s
        sq, sr, sd = (np.sqrt(params.q), np.sqrt(params.r), math.sqrt(params.q_distance))

        def f(x, u):
            c, s = ca.cos(x[2]), ca.sin(x[2])
            return ca.horzcat(c * u[0] - s * u[1], s * u[0] + c * u[1], u[2])

        def rollout(u, p):
            x = [p[:3].T]
            for k in range(u.shape[0]):
                x.append(rk4_step(f, x[-1], u[k, :], dt))
            return ca.vertcat(*x)

        def residuals(u, x, p):
            ref, box, dist = p[3:6].T, p[6:8].T, p[8]
            out = []
            for k in range(1, u.shape[0] + 1):
                out.append(((x[k, :] - ref) * sq.reshape(1, 3)).T)
                out.append((u[k - 1, :] * sr.reshape(1, 3)).T)
                out.append(sd * (ca.norm_2(x[k, :2] - box) - dist))
            return ca.vertcat(*out)

        self._mpc = LeastSquaresMPC(
            horizon=params.horizon, n_state=3, n_input=3, n_param=self.N_PARAM, rollout=rollout,
            residuals=residuals, linear=None,
            input_bound=np.array([params.v_max_mps, params.v_max_mps, params.w_max_radps]), linear_bound=None,
            options=params.solver, affine=False)

    def reset(self) -> None:
        self._mpc.reset()

    def solve(self, x_base: np.ndarray, x_target: np.ndarray, p_box_m: np.ndarray, distance_m: float,
              warm_start: bool = True) -> MPCSolution:
        """Solve one step; solution.first_input is the body-frame velocity command [m/s, m/s, rad/s]."""
        p = np.concatenate([np.asarray(x_base, float)[:3], np.asarray(x_target, float)[:3],
                            np.asarray(p_box_m, float)[:2], [float(distance_m)]])
        return self._mpc.solve_parameters(p, warm_start)


# ---- navigation MPC, eq. 4.11-4.13 -------------------------------------------------------------------------------

@dataclass(frozen=True)
class NavigationMPCParams:
    """Thesis eq. 4.11-4.13: N = 12, dt = 0.1 s, Q, R, delta_xy_max [m], delta_theta_max [rad], Q_o, obstacle slots.

    clearance_floor_m: below this clearance (||p - p_obs|| - d) the J** barrier continues linearly so it stays
    finite and keeps pushing outward (the thesis term is singular at zero clearance).
    influence_clearance_m: None is the thesis term Q_o / c^2 everywhere; a value c_i uses Q_o (1/c - 1/c_i)^2 for
    c < c_i and 0 beyond, so a goal far from the obstacle is not pulled off by the term's long 1/c^2 tail.
    """

    horizon: int = 12
    dt_s: float = 0.1
    q: tuple[float, float, float] = (1100.0, 1100.0, 550.0)
    r: tuple[float, float, float] = (700.0, 700.0, 300.0)
    delta_xy_max_m: float = 0.06
    delta_theta_max_rad: float = math.pi / 16.0
    q_obstacle: float = 1000.0
    max_obstacles: int = 1
    clearance_floor_m: float = 0.05
    influence_clearance_m: float | None = 0.4
    solver: SolverOptions = field(default_factory=lambda: SolverOptions(route="qp", qp_iterations=2))

    def __post_init__(self) -> None:
        check_mpc_params(self, 3, ("dt_s", "delta_xy_max_m", "delta_theta_max_rad", "clearance_floor_m"),
                   ("q_obstacle", "max_obstacles"))
        if self.influence_clearance_m is not None and not self.influence_clearance_m > self.clearance_floor_m:
            raise ValueError(f"influence_clearance_m must be > clearance_floor_m ({self.clearance_floor_m}): "
                             f"got {self.influence_clearance_m}")


class NavigationMPC:
    """(x_formation, reference (N,3) or (3,), obstacles) -> box displacement delta^d, thesis eq. 4.11-4.13.

    Model x' = delta (A = 0, B = I, eq. 4.12) with RK4 over dt; cost sum_k (x_k - x^d_k)' Q (.) + delta_k' R delta_k
    plus J** = sum_k Q_o / (||p_k - p_obs|| - d_obs)^2 (eq. 4.13) per active obstacle; |delta_xy|_inf <= delta_xy_max,
    |delta_theta| <= delta_theta_max. Without obstacles the problem is a QP.
    """

    def __init__(self, params: NavigationMPCParams = NavigationMPCParams()) -> None:
        self.params = params
        n, m = params.horizon, params.max_obstacles
        sq, sr, so = np.sqrt(params.q), np.sqrt(params.r), math.sqrt(params.q_obstacle)
        eps = params.clearance_floor_m
        self._n_param = 3 + 3 * n + 4 * m  # x0, reference per step, obstacles (x, y, d, active)

        influence = params.influence_clearance_m

        def inverse_clearance(c):
            barrier = ca.if_else(c > eps, 1.0 / c, 1.0 / eps - (c - eps) / eps ** 2)
            if influence is None:
                return barrier
            return ca.if_else(c < influence, barrier - 1.0 / influence, 0.0)

        def residuals(u, x, p):
            out = []
            for k in range(1, n + 1):
                ref = p[3 + 3 * (k - 1): 3 + 3 * k].T
                out.append(((x[k, :] - ref) * sq.reshape(1, 3)).T)
                out.append((u[k - 1, :] * sr.reshape(1, 3)).T)
                for j in range(m):
                    ob = p[3 + 3 * n + 4 * j: 3 + 3 * n + 4 * (j + 1)]
                    clearance = ca.norm_2(x[k, :2].T - ob[:2]) - ob[2]
                    out.append(ob[3] * so * inverse_clearance(clearance))
            return ca.vertcat(*out)

        self._mpc = LeastSquaresMPC(
            horizon=n, n_state=3, n_input=3, n_param=self._n_param, rollout=integrator_rollout(3, params.dt_s),
            residuals=residuals, linear=None,
            input_bound=np.array([params.delta_xy_max_m, params.delta_xy_max_m, params.delta_theta_max_rad]),
            linear_bound=None, options=params.solver, affine=(m == 0))

    def reset(self) -> None:
        self._mpc.reset()

    def solve(self, x_formation: np.ndarray, reference: np.ndarray,
              obstacles: list[tuple[float, float, float]] | None = None, warm_start: bool = True) -> MPCSolution:
        """Solve one step; obstacles are (x [m], y [m], d [m]) with d the minimum centre-to-centre distance.

        reference is one pose (3,) held over the horizon or a preview (N, 3) of future poses; its angles should
        be unwrapped next to x_formation's (gma, eq. 4.6). solution.first_input is delta^d = [dx, dy, dtheta].
        """
        n, m = self.params.horizon, self.params.max_obstacles
        ref = np.asarray(reference, dtype=float)
        ref = np.tile(ref[:3], (n, 1)) if ref.ndim == 1 else ref
        if ref.shape != (n, 3):
            raise ValueError(f"reference must be (3,) or ({n}, 3): got shape {ref.shape}")
        obstacles = list(obstacles or [])
        if len(obstacles) > m:
            raise ValueError(f"at most {m} obstacles (max_obstacles): got {len(obstacles)}")
        slots = np.zeros((m, 4))
        for j, (ox, oy, od) in enumerate(obstacles):
            slots[j] = (ox, oy, od, 1.0)
        p = np.concatenate([np.asarray(x_formation, float)[:3], ref.ravel(), slots.ravel()])
        return self._mpc.solve_parameters(p, warm_start)
