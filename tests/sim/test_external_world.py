"""The world of external vehicles (sim/external_world.py): sensing and truth from the agents' reported autopilot states,
as motion capture would measure them; nothing simulated, nothing imported from MuJoCo."""

from __future__ import annotations

import asyncio
import math
import subprocess
import sys
import time

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sim.external_world import STALE_S, ExternalWorld
from sim.world_config import WorldConfig
from transport.keys import Keys
from transport.messages import SenseMsg, TruthMsg, VehicleStateMsg, decode, encode
from transport.session import SessionConfig, Transport

POSITIONS = np.array([[0.0, 0.0, 3.0], [4.0, 1.0, 2.5], [1.0, 5.0, 4.0]])
YAWS = (0.0, 0.7, -2.0)


def _world(endpoint, **fields):
    loop = asyncio.new_event_loop()
    session = SessionConfig(connect=(endpoint,))
    transport = Transport(session, loop)
    config = WorldConfig(swarm="ext", vehicle="quadrotor", lockstep=False, vehicles="external", seed=5,
                         initial_positions_m=tuple(map(tuple, POSITIONS.tolist())),
                         neighbours=((1, 2), (0, 2), (0, 1)), range_pairs=frozenset({(0, 1)}), session=session,
                         **fields)
    return loop, transport, ExternalWorld(config, transport)


def _report(i: int, position, yaw: float, agent: int | None = None, quaternion=None,
            vehicle_time_s: float = -1.0) -> bytes:
    q = quaternion if quaternion is not None else Rotation.from_euler("z", yaw).as_quat(scalar_first=True).tolist()
    return encode(VehicleStateMsg(agent=i if agent is None else agent, step=0, time_s=0.0,
                                  position_m=tuple(map(float, position)), velocity_world_mps=(0.1 * i, 0.0, 0.0),
                                  quaternion_wxyz=tuple(q), angular_velocity_body_rps=(0.0, 0.0, 0.0),
                                  specific_force_body_mps2=(0.0, 0.0, 0.0), vehicle_time_s=vehicle_time_s))


def _published(world):
    """One publish, caught at the world's publishers: {vehicle: SenseMsg}, TruthMsg."""
    senses, truth = {}, []
    for i, out in enumerate(world._sense_out):
        out.put = lambda payload, i=i: senses.__setitem__(i, decode(payload, SenseMsg))
    world._truth_out.put = lambda payload: truth.append(decode(payload, TruthMsg))
    world._clock_out.put = lambda payload: None
    world._publish()
    return senses, truth[0]


@pytest.fixture
def world(loopback_router):
    loop, transport, w = _world(loopback_router)
    w._started = True
    yield w
    transport.close()
    loop.close()


def test_proximity_lists_every_vehicle_within_the_radius_in_the_body_frame(loopback_router):
    loop, transport, world = _world(loopback_router, proximity_radius_m=4.5)  # 0-1 are 4.15 m apart, the rest 5.2
    try:
        world._started = True
        keys = Keys("ext")
        for i, (p, yaw) in enumerate(zip(POSITIONS, YAWS)):
            world._take_report(keys.vehicle_reported(i), _report(i, p, yaw))
        senses, _ = _published(world)
        assert [[m.neighbour for m in senses[i].proximity] for i in range(3)] == [[1], [0], []]
        m = senses[1].proximity[0]
        d = POSITIONS[0] - POSITIONS[1]
        body_from_world = Rotation.from_euler("z", YAWS[1]).as_matrix().T
        assert np.allclose(m.bearing_body, body_from_world @ d / np.linalg.norm(d), atol=1e-9)
        assert m.range_m == pytest.approx(np.linalg.norm(d))
    finally:
        transport.close()
        loop.close()


def test_bearings_are_measured_from_the_reported_poses_in_each_body_frame(world):
    keys = Keys("ext")
    for i, (p, yaw) in enumerate(zip(POSITIONS + [[0.5, -0.5, 0.2]], YAWS)):
        world._take_report(keys.vehicle_reported(i), _report(i, p, yaw))
    senses, truth = _published(world)
    moved = POSITIONS + [[0.5, -0.5, 0.2]]
    assert np.allclose(truth.positions_m, moved)
    for i in range(3):
        rows = {m.neighbour: (np.array(m.bearing_body), m.range_m) for m in senses[i].measurements}
        assert sorted(rows) == [j for j in range(3) if j != i]
        body_from_world = Rotation.from_euler("z", YAWS[i]).as_matrix().T
        for j, (bearing, range_m) in rows.items():
            d = moved[j] - moved[i]
            assert np.allclose(bearing, body_from_world @ d / np.linalg.norm(d), atol=1e-9)
            if {i, j} == {0, 1}:
                assert range_m == pytest.approx(np.linalg.norm(d))
            else:
                assert math.isnan(range_m)


def test_a_vehicle_whose_reports_stopped_is_not_measured_and_shows_holding(world):
    keys = Keys("ext")
    for i, (p, yaw) in enumerate(zip(POSITIONS, YAWS)):
        world._take_report(keys.vehicle_reported(i), _report(i, p, yaw))
    world.reported_wall_s[2] = time.monotonic() - 2 * STALE_S  # its last report is old: out of the volume
    senses, truth = _published(world)
    assert [m.neighbour for m in senses[0].measurements] == [1]
    assert senses[2].measurements == []
    assert truth.holding[2] is True


def test_malformed_reports_are_counted_and_never_reach_the_state(world):
    keys = Keys("ext")
    before = world.positions_m.copy()
    world._take_report(keys.vehicle_reported(1), _report(0, [9.0, 9.0, 9.0], 0.0))           # agent 0 on 1's key
    world._take_report(keys.vehicle_reported(1), _report(1, [9.0, 9.0, 9.0], 0.0, quaternion=[2.0, 0, 0, 0]))
    world._take_report(keys.vehicle_reported(1), b"\x00garbage")
    nan = encode(VehicleStateMsg(agent=1, step=0, time_s=0.0, position_m=(math.nan, 0.0, 0.0),
                                 velocity_world_mps=(0.0, 0.0, 0.0), quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
                                 angular_velocity_body_rps=(0.0, 0.0, 0.0), specific_force_body_mps2=(0.0, 0.0, 0.0)))
    world._take_report(keys.vehicle_reported(1), nan)
    assert world.status.rejected + world.status.decode_errors == 4
    assert np.array_equal(world.positions_m, before) and world.reports == 0


def test_reports_reach_the_world_over_zenoh(loopback_router):
    loop, transport, world = _world(loopback_router)
    try:
        out = transport.publisher(Keys("ext").vehicle_reported(1))

        async def send_until_taken() -> None:
            deadline = time.monotonic() + 10.0
            while world.reports == 0 and time.monotonic() < deadline:
                out.put(_report(1, [7.0, -3.0, 2.0], 0.0))
                await asyncio.sleep(0.05)
                world._pump()

        loop.run_until_complete(send_until_taken())
        assert world.positions_m[1].tolist() == [7.0, -3.0, 2.0]
    finally:
        transport.close()
        loop.close()


@pytest.mark.processes
def test_the_external_world_imports_no_mujoco():
    code = "import sys, sim.external_world; sys.exit(1 if 'mujoco' in sys.modules else 0)"
    assert subprocess.run([sys.executable, "-c", code], timeout=60).returncode == 0


def test_a_sense_is_stamped_with_the_instant_of_the_reported_attitude_it_was_measured_with(world):
    """The agent rotates its body bearings back with the attitude of that instant on its autopilot's clock
    (agent.links.attitude_history), the very one the world measured them with; a report without one: -1."""
    keys = Keys("ext")
    for i, (p, yaw) in enumerate(zip(POSITIONS, YAWS)):
        world._take_report(keys.vehicle_reported(i), _report(i, p, yaw, vehicle_time_s=(12.34 + i if i < 2 else -1.0)))
    senses, _ = _published(world)
    assert [senses[i].vehicle_time_s for i in range(3)] == [12.34, 13.34, -1.0]



def test_a_world_behind_the_wall_clock_drops_the_steps_it_had_no_time_for(loopback_router):
    """The autopilots fly on the wall clock: a world that spent 0.4 s on one step (cameras on a busy machine) goes on
    at the wall's step, counting the steps it dropped, instead of running late."""
    loop, transport, world = _world(loopback_router, duration_s=1.0)
    try:
        world._started = True
        publish, slow = world._publish, [True]

        def publish_slowly(clock: bool = True) -> None:
            publish(clock)
            if clock and world.step_index == 3 and slow:
                slow.clear()
                time.sleep(0.4)
        world._publish = publish_slowly
        status = loop.run_until_complete(world.run())
    finally:
        transport.close()
        loop.close()
    assert status.step == 20 and status.time_s == pytest.approx(1.0) and status.final  # the whole second
    assert status.steps_skipped >= 6  # 0.4 s is 8 steps of 0.05 s; the world wakes at step 3's time (0.10-0.15 s)
    assert status.camera_exposures_dropped == 0  # no cameras


def test_the_exposures_of_dropped_steps_are_counted(world):
    world.scene = object()  # as if its robots saw with cameras (3 vehicles, each exposing every 2nd step)
    world.step_index = 4
    world._skip_to(15, steps_total=600)  # steps 5..14 dropped, 15 is due now
    assert world.step_index == 14 and world.status.steps_skipped == 10
    assert world.status.camera_exposures_dropped == 15
    world._skip_to(15, steps_total=600)  # on time: nothing dropped
    world._skip_to(700, steps_total=600)  # never past the end
    assert world.step_index == 599 and world.status.steps_skipped == 10 + 585
    world.scene = None
