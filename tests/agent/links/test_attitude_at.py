"""Over MAVLink a measurement takes the attitude of its own instant (stamped on the autopilot's clock), not the newest
report: the attitude history against the physics' truth through the sim's MavlinkEndpoint over real UDP."""

from __future__ import annotations

import math

import numpy as np
from scipy.spatial.transform import Rotation

from agent.links.attitude_history import MAX_EXTRAPOLATION_S, AttitudeHistory
from agent.links.readings import Measurement, SenseReading, VehicleReading
from agent.state_pairing import StateSensePairing
from tests.agent.links.test_mavlink import flights  # noqa: F401 - the fixture
from tests.agent.test_failsafes import make_agent, step


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(Rotation.from_matrix(a.T @ b).magnitude())


def _spinning(time_s: float, rates_rps: np.ndarray, start: np.ndarray) -> np.ndarray:
    return start @ Rotation.from_rotvec(rates_rps * time_s).as_matrix()


def test_between_reports_it_interpolates_and_past_the_newest_it_integrates_the_body_rates():
    rates = np.radians([200.0, -120.0, 30.0])  # body rates of a quadrotor's burst near the formation
    start = Rotation.from_euler("xyz", [5.0, -3.0, 40.0], degrees=True).as_matrix()
    history = AttitudeHistory()
    for k in range(10):  # reports at 25 Hz
        history.add(0.04 * k, _spinning(0.04 * k, rates, start), rates)
    newest = history.at(0.36)
    for t in (0.1, 0.17, 0.203, 0.36, 0.38):
        assert _angle_deg(history.at(t), _spinning(t, rates, start)) < 0.05, t
    # the control: the newest report, as the link gave before, is off by the rotation since the instant
    assert _angle_deg(newest, _spinning(0.34, rates, start)) > 4.0
    assert history.at(0.36 + MAX_EXTRAPOLATION_S + 0.01) is None  # too far past the newest
    assert history.at(-0.5) is None  # older than every report kept
    history.clear()
    assert history.at(0.2) is None


def test_the_endpoints_clock_pairs_a_past_instant_with_its_true_attitude(flights):  # noqa: F811
    """A tilting quadrotor: ATTITUDE at 50 Hz on the physics' 100 Hz; each instant of the last 0.1 s (reports and the
    instants between them) gets its true attitude within a fraction of a degree; the newest report is degrees off."""
    flight = flights("ardupilot", position_m=(0.0, 0.0, 2.0))
    vehicle, endpoint, world = flight.vehicle, flight.endpoint, flight.world
    truth: list[tuple[float, np.ndarray]] = []

    def step_world() -> None:
        world.step(0.01)
        endpoint.poll(world.time_s)
        vehicle.poll()
        truth.append((endpoint.clock_s(world.time_s), world.vehicle_state(0).rotation_world_body.copy()))

    while vehicle.latest_state() is None and world.time_s < 2.0:
        step_world()
    assert vehicle.latest_state() is not None
    errors, newest_errors = [], []
    for k in range(12):  # velocity steps back and forth: the cascade tilts the body hard
        vehicle.send_velocity(np.array([1.0 if k % 2 else -1.0, 0.5, 0.0]), 0.0, step=k, time_s=world.time_s)
        for _ in range(25):
            step_world()
        # the reading says which instant its attitude is of (what an external vehicle's report carries)
        assert 0.0 <= truth[-1][0] - vehicle.latest_state().attitude_time_s < 0.021
        for clock_s, rotation in truth[-10:]:
            errors.append(_angle_deg(vehicle.attitude_at(clock_s), rotation))
            newest_errors.append(_angle_deg(vehicle.latest_state().rotation_world_body, rotation))
    # measured: reports' own instants to 1e-5 deg, between them (slerp over 20 ms of a hard tilt) at most 0.4 deg
    assert max(errors) < 0.6 and np.median(errors) < 0.05
    # the control: it tilted, and the newest report is not the instant's (measured: up to 16 deg, median 2.2)
    assert max(newest_errors) > 5.0 and np.median(newest_errors) > 1.0


def test_the_agent_rotates_measurements_stamped_on_the_autopilots_clock_by_that_instants_attitude():
    """A hardware reading (step -1) whose link knows the attitude at the measurement's instant: the shared world
    bearings are rotated by it, not by the newest state's."""
    yawed = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    asked: list[float] = []
    agent, vehicle, sensing, close = make_agent()
    shared = []
    agent.shares.publish = shared.append
    try:
        agent._pairing = StateSensePairing(lambda t: asked.append(t) or np.eye(3))
        vehicle.state = VehicleReading(-1, 3.0, np.zeros(3), np.zeros(3), yawed, True, False, False)
        measurements = (Measurement(1, (1.0, 0.0, 0.0), math.nan), Measurement(2, (0.0, 1.0, 0.0), math.nan))
        sensing.reading = SenseReading(0, 0.0, measurements, vehicle_time_s=2.96)
        step(agent, 0, 0.0)
        assert asked == [2.96]
        np.testing.assert_allclose([b.bearing_world for b in shared[-1].bearings], [(1, 0, 0), (0, 1, 0)], atol=1e-12)
        sensing.reading = SenseReading(1, 0.05, measurements)  # not stamped: the newest state's attitude, as before
        step(agent, 1, 0.05)
        np.testing.assert_allclose([b.bearing_world for b in shared[-1].bearings], [(0, 1, 0), (-1, 0, 0)], atol=1e-12)
    finally:
        close()
