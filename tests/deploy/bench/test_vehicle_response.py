"""deploy/bench/vehicle_response.py on responses whose figures are known in closed form."""

import math

import numpy as np
import pytest

from deploy.bench.vehicle_response import first_order_plus_delay, sine_gain_phase, step_metrics

TAU_S, DELAY_S = 0.2, 0.1


def _first_order_step(time_s: np.ndarray, start_s: float) -> np.ndarray:
    after = np.maximum(time_s - start_s - DELAY_S, 0.0)
    return 1.0 - np.exp(-after / TAU_S)


def test_step_metrics_of_a_first_order_lag_plus_delay():
    time_s = np.arange(0.0, 3.0, 0.001)
    metrics = step_metrics(time_s, _first_order_step(time_s, 0.5), 0.5, 3.0, 1.0)
    assert metrics.overshoot == 0.0
    assert metrics.rise_time_s == pytest.approx(TAU_S * math.log(9.0), abs=2e-3)
    assert metrics.settling_time_s == pytest.approx(DELAY_S + TAU_S * math.log(50.0), abs=2e-3)
    assert metrics.steady_state_error == pytest.approx(0.0, abs=1e-4)


def test_step_metrics_of_an_underdamped_response_see_its_overshoot_and_late_settling():
    time_s = np.arange(0.0, 4.0, 0.001)
    zeta, wn = 0.3, 10.0
    wd = wn * math.sqrt(1.0 - zeta**2)
    response = 1.0 - np.exp(-zeta * wn * time_s) * (np.cos(wd * time_s) + zeta / math.sqrt(1 - zeta**2)
                                                    * np.sin(wd * time_s))
    metrics = step_metrics(time_s, 2.0 * response, 0.0, 4.0, 2.0)  # a 2 m/s step: normalised by the amplitude
    assert metrics.overshoot == pytest.approx(math.exp(-zeta * math.pi / math.sqrt(1 - zeta**2)), abs=1e-3)
    assert metrics.settling_time_s > 1.0  # about 4 / (zeta wn) = 1.3 s


def test_a_response_still_outside_the_band_at_the_end_has_no_settling_time():
    time_s = np.arange(0.0, 1.0, 0.01)
    assert math.isnan(step_metrics(time_s, 0.5 * np.ones_like(time_s), 0.0, 1.0, 1.0).settling_time_s)


def test_sine_gain_and_phase_of_a_first_order_lag():
    frequency_hz = 1.0
    w = 2.0 * math.pi * frequency_hz
    time_s = np.arange(0.0, 3.0, 0.01)
    gain, phase = 1.0 / math.hypot(1.0, w * TAU_S), -math.atan(w * TAU_S)
    response = 0.2 * gain * np.sin(w * time_s + phase)
    measured_gain, measured_phase_deg = sine_gain_phase(time_s, 0.2 * np.sin(w * time_s), response, frequency_hz)
    assert measured_gain == pytest.approx(gain, rel=1e-6)
    assert measured_phase_deg == pytest.approx(math.degrees(phase), abs=1e-4)


def test_first_order_plus_delay_fit_recovers_the_lag():
    time_s = np.arange(0.0, 3.0, 0.05)  # the 20 Hz state stream
    tau_s, delay_s = first_order_plus_delay(time_s, _first_order_step(time_s, 0.5), 0.5, 3.0, 1.0)
    assert (tau_s, delay_s) == pytest.approx((TAU_S, DELAY_S), abs=5e-3)


def test_lag_from_frequency_response_recovers_a_first_order_plus_delay():
    from deploy.bench.vehicle_response import lag_from_frequency_response
    frequencies = [0.5, 1.0, 2.0]
    w = [2.0 * math.pi * f for f in frequencies]
    gains = [1.0 / math.hypot(1.0, x * TAU_S) for x in w]
    phases = [-math.degrees(math.atan(x * TAU_S) + x * DELAY_S) for x in w]
    assert lag_from_frequency_response(frequencies, gains, phases) == pytest.approx((TAU_S, DELAY_S), abs=1e-4)
