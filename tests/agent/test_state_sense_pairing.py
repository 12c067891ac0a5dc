"""The law runs on the vehicle state of the measurements' own step, even when a tick finds the next step's state."""

import math

import numpy as np

from agent.links.readings import Measurement, SenseReading, VehicleReading
from agent.state_pairing import StateSensePairing
from tests.agent.test_failsafes import make_agent, step

YAWED_90 = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])


def _state(step_index: int, rotation: np.ndarray) -> VehicleReading:
    return VehicleReading(step_index, 0.05 * step_index, np.zeros(3), np.zeros(3), rotation, True, False, False)


def test_a_tick_between_a_steps_state_and_its_measurements_rotates_them_by_their_own_attitude():
    """Step 1's state (turned 90 deg) has arrived, step 1's measurements not yet: the bearings the agent shares (and
    its law uses) are step 0's, rotated by step 0's attitude, not by the next step's."""
    agent, vehicle, sensing, close = make_agent()
    shared = []
    agent.shares.publish = shared.append
    try:
        measurements = (Measurement(1, (1.0, 0.0, 0.0), math.nan), Measurement(2, (0.0, 1.0, 0.0), math.nan))
        vehicle.state, sensing.reading = _state(0, np.eye(3)), SenseReading(0, 0.0, measurements)
        step(agent, 0, 0.0)
        vehicle.state = _state(1, YAWED_90)  # the next state came in; its measurements are still on the way
        step(agent, 1, 0.05)
        bearings = [b.bearing_world for b in shared[-1].bearings]
        np.testing.assert_allclose(bearings, [(1.0, 0.0, 0.0), (0.0, 1.0, 0.0)], atol=1e-12)
    finally:
        close()


def test_pairing_takes_the_state_of_the_measurements_step_and_passes_hardware_readings():
    pairing = StateSensePairing()
    s0, s1, s2 = (_state(k, np.eye(3)) for k in range(3))
    m0, m1 = SenseReading(0, 0.0, ()), SenseReading(1, 0.05, ())
    assert pairing.pair(s0, m0) == (s0, m0)
    assert pairing.pair(s1, m0) == (s0, m0)  # the state ran ahead
    assert pairing.pair(s1, m1) == (s1, m1)
    assert pairing.pair(s2, m1) == (s1, m1)
    hardware = VehicleReading(-1, 12.3, np.zeros(3), np.zeros(3), np.eye(3), True, False, False)
    assert pairing.pair(hardware, m1) == (hardware, m1)  # no step to pair by
    assert pairing.pair(None, m1) == (None, m1)
    later = StateSensePairing()
    assert later.pair(s0, m1) == (s0, m1)  # measurements ahead of every state: the newest state, as it comes
