"""`zenflock check`: a formation gain that leaves the vehicle's velocity loop a small phase margin is one warning line."""

import math

import pytest

from deploy.check import check_scenario
from deploy.scenario import load_scenario
from deploy.metrics.vehicle_lag import VelocityLag, phase_margin_deg
from tests.deploy.conftest import SCENARIOS


def _check(overrides: dict) -> tuple[bool, list[str]]:
    lines: list[str] = []
    ok = check_scenario(load_scenario(SCENARIOS / "quad3.toml", overrides), echo=lines.append)
    return ok, lines


def test_quad3_as_shipped_has_margin_and_no_warning():
    ok, lines = _check({})
    margin = [line for line in lines if line.startswith("velocity loop:")]
    assert ok and len(margin) == 1 and "on the quadrotor" in margin[0], lines
    assert not any("warning" in line for line in lines), lines


def test_a_gain_too_high_for_the_quadrotor_warns_in_one_line_but_is_not_an_error():
    ok, lines = _check({"control.gain": 2.5})
    warnings = [line for line in lines if "warning" in line]
    assert ok, lines  # a warning, not a refusal
    assert len(warnings) == 1 and "phase margin" in warnings[0] and "lower control.gain" in warnings[0], lines
    # the same gain on point vehicles (no attitude to tilt first) keeps its margin
    ok, lines = _check({"control.gain": 2.5, "agents.vehicle": "point"})
    assert ok and not any("warning" in line for line in lines), lines


def test_phase_margin_of_an_integrator_with_lag_and_delay():
    assert phase_margin_deg(2.0, VelocityLag(0.0, 0.1)) == pytest.approx(90.0 - math.degrees(0.2))
    # tau = 0.5 s, gain 2/s: crossover where w sqrt(1 + w^2 / 4) = 2, i.e. w^2 = 2 (sqrt(5) - 1)
    w = math.sqrt(2.0 * (math.sqrt(5.0) - 1.0))
    assert phase_margin_deg(2.0, VelocityLag(0.5, 0.0)) == pytest.approx(90.0 - math.degrees(math.atan(0.5 * w)))
