"""Each vehicle's velocity loop as an agent meets it (a first-order-plus-delay model measured by `bench vehicle`), and
the phase margin a formation law's gain leaves around it: what `zenflock check` warns about.

The formation closes a loop around the vehicle's: linearised at the desired formation the law is u = J p (J from
control.batch_sim.formation_velocities, the same maths the agents run), so each mode of J with rate lambda (1/s) sees
the open loop lambda exp(-s delay) / (s (tau s + 1)). Its phase margin at the crossover is 90 deg - atan(w tau) -
w delay (Astrom & Murray, Feedback Systems, 2008, sec. 10.3); the fastest mode (largest lambda) has the least.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import brentq

from control.batch_sim import formation_velocities

MIN_PHASE_MARGIN_DEG = 45.0
MEASURED_AT_RATE_HZ = 20.0  # the bench's setpoint rate: the delays below hold one step of it


@dataclass(frozen=True)
class VelocityLag:
    """exp(-s delay_s) / (time_constant_s s + 1) from the agent's velocity setpoints to the velocity it reads back."""

    time_constant_s: float
    delay_s: float


# Measured with `zenflock bench vehicle --vehicle quadrotor --json q.json` and `... --vehicle point --json p.json`
# (Zenoh, lockstep, 20 Hz; the small-signal fit of the 0.5, 1, 2 Hz sines: <axis>_loop_time_constant_s and
# <axis>_loop_delay_s). The quadrotor cascade of issue 15; before it, horizontal was (0.247 s, 0.144 s).
VELOCITY_LAGS: dict[str, dict[str, VelocityLag]] = {
    "quadrotor": {"horizontal": VelocityLag(0.058, 0.074), "vertical": VelocityLag(0.062, 0.036)},
    "point": {"horizontal": VelocityLag(0.0, 0.050), "vertical": VelocityLag(0.0, 0.050)},
}


def lag_at_rate(lag: VelocityLag, rate_hz: float, realtime: bool) -> VelocityLag:
    """The measured lag at another control rate (one step of it instead of one 20 Hz step) and, in realtime, half a
    step more: an agent's ticks fall anywhere within the world's step, whose commands it takes in once per step."""
    delay_s = lag.delay_s - 1.0 / MEASURED_AT_RATE_HZ + 1.0 / rate_hz + (0.5 / rate_hz if realtime else 0.0)
    return VelocityLag(lag.time_constant_s, max(delay_s, 0.0))


def phase_margin_deg(loop_gain_per_s: float, lag: VelocityLag) -> float:
    """Phase margin (deg) of loop_gain exp(-s delay) / (s (tau s + 1)), whose gain crosses 1 where
    loop_gain = w sqrt(1 + (w tau)^2)."""
    if not loop_gain_per_s > 0.0:
        return 90.0
    tau = lag.time_constant_s
    crossover = brentq(lambda w: w * math.sqrt(1.0 + (w * tau) ** 2) - loop_gain_per_s, 0.0, loop_gain_per_s)
    return 90.0 - math.degrees(math.atan(crossover * tau) + crossover * lag.delay_s)


def formation_loop_gain_per_s(desired_m: np.ndarray, edges, *, law: str, gain: float, distance_gain: float,
                              dimension: int, range_edges=(), step_m: float = 1e-6) -> float:
    """The fastest rate (1/s) of the linearised formation u = J p at the desired formation: J's largest eigenvalue
    magnitude, by central differences of the same law the agents run."""
    desired = np.asarray(desired_m, dtype=float)
    count = len(desired)
    axes = range(dimension)

    def velocities(positions: np.ndarray) -> np.ndarray:
        return formation_velocities(positions, desired, list(edges), law=law, gain=gain, dimension=dimension,
                                    range_edges=tuple(range_edges), distance_gain=distance_gain)[:, :dimension]

    columns = []
    for i in range(count):
        for axis in axes:
            offset = np.zeros_like(desired)
            offset[i, axis] = step_m
            columns.append(((velocities(desired + offset) - velocities(desired - offset)) / (2 * step_m)).ravel())
    jacobian = np.array(columns).T
    return float(np.max(np.abs(np.linalg.eigvals(jacobian))))


def phase_margin_warning(vehicle: str, loop_gain_per_s: float, rate_hz: float, realtime: bool) -> str | None:
    """One line when the formation's fastest mode leaves less than MIN_PHASE_MARGIN_DEG on this vehicle, else None."""
    lags = VELOCITY_LAGS.get(vehicle)
    if lags is None:
        return None
    margins = {axis: phase_margin_deg(loop_gain_per_s, lag_at_rate(lag, rate_hz, realtime)) for axis, lag in lags.items()}
    axis, margin = min(margins.items(), key=lambda item: item[1])
    if margin >= MIN_PHASE_MARGIN_DEG:
        return None
    return (f"control.gain gives the formation a fastest mode of {loop_gain_per_s:.2f}/s: with the {vehicle}'s "
            f"{axis} velocity loop ({lags[axis].time_constant_s * 1e3:.0f} ms lag, "
            f"{lag_at_rate(lags[axis], rate_hz, realtime).delay_s * 1e3:.0f} ms delay at {rate_hz:g} Hz) the phase "
            f"margin is {margin:.0f} deg (< {MIN_PHASE_MARGIN_DEG:.0f}): expect ringing; lower control.gain")
