"""`zenflock bench mpc`: solve times of the three carry MPCs per route (ipopt, QP via OSQP / qpOASES), warm/cold."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time

import numpy as np

from control.carry_mpc import BasesMPCParams, BasesVelocityMPC, NavigationMPC, NavigationMPCParams, SolverOptions
from control.carry_velocity import DisplacementMPC, DisplacementMPCParams
from deploy.bench.dispatch import BenchOptions

ROUTES = {"ipopt": SolverOptions(route="ipopt"), "qp_osqp": SolverOptions(route="qp", qp_solver="osqp"),
          "qp_qpoases": SolverOptions(route="qp", qp_solver="qpoases")}
OBSTACLE = (0.1, -0.3, 0.6)
GRASP_M = np.array([[0.0, 0.14, 0.0], [-0.1212, -0.07, 0.0], [0.1212, -0.07, 0.0]])


@contextlib.contextmanager
def _quiet_stdout(enabled: bool):
    """qpOASES prints its licence banner from C on first use: send fd 1 to /dev/null while timing it."""
    if not enabled:
        yield
        return
    sys.stdout.flush()
    saved = os.dup(1)
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 1)
        yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
        os.close(devnull)


def _build(mpc: str, solver: SolverOptions):
    if mpc == "bases":
        return BasesVelocityMPC(BasesMPCParams(solver=solver))
    if mpc.startswith("navigation"):
        return NavigationMPC(NavigationMPCParams(solver=solver, max_obstacles=1 if mpc.endswith("obstacle") else 0))
    return DisplacementMPC(DisplacementMPCParams(solver=solver))


def _solve(controller, mpc: str, args: tuple, warm: bool):
    if mpc == "bases":
        return controller.solve(*args, warm_start=warm)
    if mpc.startswith("navigation"):
        x, ref = args
        return controller.solve(x, ref, [OBSTACLE] if mpc.endswith("obstacle") else None, warm_start=warm)
    return controller.solve(*args, warm_start=warm)


def _sequence(mpc: str, samples: int) -> list[tuple]:
    """A closed-loop parameter sequence (the MPC's own model driven by its ipopt solution) to time every route on."""
    controller = _build(mpc, ROUTES["ipopt"])
    out = []
    if mpc == "bases":
        x = np.array([0.35, -0.1, 0.3])
        for k in range(samples):
            t = 0.1 * k
            box = np.array([0.5 * math.cos(0.05 * t), 0.5 * math.sin(0.05 * t)])
            target = np.r_[box + [-0.52, 0.0], 0.0]
            args = (x.copy(), target, box, 0.52)
            out.append(args)
            x = controller.solve(*args).states[1]
    elif mpc.startswith("navigation"):
        x = np.array([1.0, 1.0, math.pi / 2])
        goal = np.array([-1.0, -1.5, math.pi / 2])
        for _ in range(samples):
            args = (x.copy(), goal)
            out.append(args)
            x = x + 0.14 * _solve(controller, mpc, args, True).first_input  # formation speed ~1.4 delta, 10 Hz
    else:
        x = np.array([0.0, 0.0, 0.44, 0.0, 0.0, 0.0])
        for k in range(samples):
            t = 0.01 * k
            target = np.array([0.06 * math.cos(t), 0.06 * math.sin(t), 0.45, 0.0, 0.0, 0.1 * math.sin(t)])
            args = (x.copy(), target, GRASP_M, np.array([0.0, 2.09, -2.09]))
            out.append(args)
            x = controller.solve(*args).states[1]
    return out


def bench_mpc(samples: int = 200, mpcs: tuple[str, ...] = ("bases", "navigation", "navigation_obstacle",
                                                             "displacement"),
              routes: tuple[str, ...] = tuple(ROUTES)) -> dict:
    """Median and p99 solve time [ms] per MPC, route and warm/cold start, with first-input agreement against ipopt.

    Keys: '<mpc>_<route>_<warm|cold>_median_ms', '_p99_ms', '<mpc>_<route>_max_u0_diff' (infinity norm against the
    ipopt route on the same closed-loop sequence; also '_median_u0_diff'), and '<mpc>_fastest_route' (fastest warm
    median among routes whose median first-input difference to ipopt is below 1e-4).
    """
    if samples < 5:
        raise ValueError(f"samples must be >= 5: got {samples}")
    unknown = [r for r in routes if r not in ROUTES]
    if unknown:
        raise ValueError(f"unknown route(s) {unknown}: expected some of {list(ROUTES)}")
    result: dict = {"samples": samples}
    for mpc in mpcs:
        seq = _sequence(mpc, samples)
        first_inputs: dict[str, np.ndarray] = {}
        for route in routes:
            for warm in (True, False):
                times, u0 = [], []
                with _quiet_stdout(route == "qp_qpoases"):
                    controller = _build(mpc, ROUTES[route])
                    for args in seq:
                        t0 = time.perf_counter()
                        sol = _solve(controller, mpc, args, warm)
                        times.append(time.perf_counter() - t0)
                        u0.append(sol.first_input)
                ms = 1e3 * np.asarray(times[2:])
                tag = f"{mpc}_{route}_{'warm' if warm else 'cold'}"
                result[f"{tag}_median_ms"] = float(np.median(ms))
                result[f"{tag}_p99_ms"] = float(np.percentile(ms, 99))
                if warm:
                    first_inputs[route] = np.asarray(u0)
        if "ipopt" in first_inputs:
            agree = []
            for route, u0 in first_inputs.items():
                diff = np.max(np.abs(u0 - first_inputs["ipopt"]), axis=1)
                result[f"{mpc}_{route}_max_u0_diff"] = float(diff.max())
                result[f"{mpc}_{route}_median_u0_diff"] = float(np.median(diff))
                if np.median(diff) < 1e-4:
                    agree.append(route)
            result[f"{mpc}_fastest_route"] = min(agree, key=lambda r: result[f"{mpc}_{r}_warm_median_ms"])
    return result



def run(options: BenchOptions) -> dict:
    """`zenflock bench mpc`: every MPC on every route, 200 samples."""
    return bench_mpc()
