"""`bench vehicle`'s figures from sampled responses: step metrics, sine gain and phase, a first-order-plus-delay fit.

Pure numpy/scipy on (time, setpoint, response) samples; nothing here knows where the samples came from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares

SETTLING_BAND = 0.02  # 2 % settling time


@dataclass(frozen=True)
class StepMetrics:
    """A step of `amplitude` at `start_s`: what the response did after it (times from the step, seconds)."""

    overshoot: float            # (peak - amplitude) / amplitude, 0 if it never passes the setpoint
    rise_time_s: float          # 10 % -> 90 % of the amplitude (nan if never reached)
    settling_time_s: float      # last time outside +-2 % of the amplitude (nan if never inside)
    steady_state_error: float   # (amplitude - mean of the last 0.5 s) / amplitude


def _crossing_s(time_s: np.ndarray, value: np.ndarray, level: float) -> float:
    """First time `value` reaches `level`, linearly interpolated between samples (nan if never)."""
    above = np.flatnonzero(value >= level)
    if not len(above):
        return math.nan
    k = int(above[0])
    if k == 0:
        return float(time_s[0])
    t0, t1, v0, v1 = time_s[k - 1], time_s[k], value[k - 1], value[k]
    return float(t0 + (level - v0) / (v1 - v0) * (t1 - t0))


def step_metrics(time_s: np.ndarray, response: np.ndarray, start_s: float, end_s: float,
                 amplitude: float, initial: float = 0.0) -> StepMetrics:
    """Metrics of the response to a step from `initial` to `initial + amplitude` at start_s, held until end_s.

    The samples are taken at their own times (a 20 Hz state stream: 50 ms resolution, crossings interpolated).
    """
    inside = (time_s >= start_s) & (time_s < end_s)
    t = time_s[inside] - start_s
    y = (response[inside] - initial) / amplitude  # normalised: 0 -> 1
    if len(t) < 4:
        raise ValueError(f"step at {start_s} s: {len(t)} samples before {end_s} s, need at least 4")
    rise = _crossing_s(t, y, 0.9) - _crossing_s(t, y, 0.1)
    outside = np.flatnonzero(np.abs(y - 1.0) > SETTLING_BAND)
    if not len(outside):
        settling = 0.0
    elif outside[-1] == len(y) - 1:
        settling = math.nan  # still outside the band at the end of the hold
    else:
        k = int(outside[-1])  # the crossing into the band, between sample k (outside) and k + 1 (inside)
        e0, e1 = abs(y[k] - 1.0), abs(y[k + 1] - 1.0)
        settling = float(t[k] + (e0 - SETTLING_BAND) / (e0 - e1) * (t[k + 1] - t[k]))
    tail = y[t >= t[-1] - 0.5]
    return StepMetrics(overshoot=max(0.0, float(y.max()) - 1.0), rise_time_s=float(rise),
                       settling_time_s=settling, steady_state_error=float(1.0 - tail.mean()))


def sine_gain_phase(time_s: np.ndarray, setpoint: np.ndarray, response: np.ndarray,
                    frequency_hz: float) -> tuple[float, float]:
    """(gain, phase deg) of response relative to setpoint at frequency_hz: each fitted as a sin + b cos + c.

    Both are fitted on the same samples, so the setpoint's own sampling (a zero-order hold at the agent's rate) is
    part of the loop being measured only if `setpoint` is what the vehicle was given at each sample's time.
    """
    w = 2.0 * math.pi * frequency_hz
    basis = np.column_stack((np.sin(w * time_s), np.cos(w * time_s), np.ones_like(time_s)))
    (a_in, b_in, _), *_ = np.linalg.lstsq(basis, setpoint, rcond=None)
    (a_out, b_out, _), *_ = np.linalg.lstsq(basis, response, rcond=None)
    gain = math.hypot(a_out, b_out) / math.hypot(a_in, b_in)
    phase = math.degrees(math.atan2(b_out, a_out) - math.atan2(b_in, a_in))
    return gain, (phase + 180.0) % 360.0 - 180.0


def first_order_plus_delay(time_s: np.ndarray, response: np.ndarray, start_s: float, end_s: float,
                           amplitude: float) -> tuple[float, float]:
    """(time constant s, delay s) of y = 1 - exp(-(t - delay) / tau) fitted to a step response (least squares)."""
    inside = (time_s >= start_s) & (time_s < end_s)
    t, y = time_s[inside] - start_s, response[inside] / amplitude

    def residual(x: np.ndarray) -> np.ndarray:
        tau, delay = x
        return np.where(t > delay, 1.0 - np.exp(-(t - delay) / tau), 0.0) - y

    fit = least_squares(residual, x0=(0.2, 0.05), bounds=((1e-3, 0.0), (5.0, 1.0)))
    return float(fit.x[0]), float(fit.x[1])


def lag_from_frequency_response(frequency_hz: list[float], gain: list[float],
                                phase_deg: list[float]) -> tuple[float, float]:
    """(time constant s, delay s) of exp(-s delay) / (tau s + 1) fitted to measured gains and phases (complex least
    squares): the small-signal loop, as a formation's small corrections meet it (a 1 m/s step meets the limits)."""
    w = 2.0 * np.pi * np.asarray(frequency_hz, dtype=float)
    measured = np.asarray(gain) * np.exp(1j * np.radians(np.asarray(phase_deg)))

    def residual(x: np.ndarray) -> np.ndarray:
        tau, delay = x
        error = np.exp(-1j * w * delay) / (1.0 + 1j * w * tau) - measured
        return np.concatenate((error.real, error.imag))

    fit = least_squares(residual, x0=(0.1, 0.05), bounds=((0.0, 0.0), (5.0, 1.0)))
    return float(fit.x[0]), float(fit.x[1])
