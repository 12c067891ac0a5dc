"""[estimation] frame = "local": what the world sends each vehicle's agent is that vehicle's own odometry (seeded yaw
and origin offset, gravity shared), its setpoints are read in that frame, and world/truth stays the world's; agent/
code never reads a truth key."""

import asyncio
import math
import re
from pathlib import Path

import numpy as np

from sim.local_frames import LocalFrames
from transport.messages import CommandMsg, TruthMsg, VehicleStateMsg, decode
from transport.session import SessionConfig, Transport

ROOT = Path(__file__).resolve().parents[2]


def _rotation_wxyz(q):
    from scipy.spatial.transform import Rotation
    w, x, y, z = q
    return Rotation.from_quat([x, y, z, w]).as_matrix()


def test_seeded_frames_are_reproducible_and_bounded():
    frames = LocalFrames.seeded(200, 5.0, seed=7, dimension=2)
    again = LocalFrames.seeded(200, 5.0, seed=7, dimension=2)
    assert np.array_equal(frames.yaws_rad, again.yaws_rad) and np.array_equal(frames.origins_m, again.origins_m)
    assert np.all(np.abs(frames.yaws_rad) <= math.pi)
    assert np.ptp(frames.yaws_rad) > 0.9 * 2 * math.pi  # the whole circle, not a small perturbation
    assert np.all(np.linalg.norm(frames.origins_m, axis=1) <= 5.0) and np.all(frames.origins_m[:, 2] == 0.0)
    assert not np.array_equal(frames.yaws_rad, LocalFrames.seeded(200, 5.0, seed=8).yaws_rad)


def _local_world(endpoint, frame):
    from sim.world_config import WorldConfig
    from sim.world_process import World
    loop = asyncio.new_event_loop()
    transport = Transport(SessionConfig(connect=(endpoint,)), loop)
    config = WorldConfig(swarm="frames", vehicle="point", lockstep=False, seed=11, frame=frame, local_offset_m=5.0,
                         initial_positions_m=((0.0, 0.0, 0.0), (2.0, 0.0, 0.0), (1.0, 2.0, 0.0)),
                         neighbours=((1, 2), (0, 2), (0, 1)), session=SessionConfig(connect=(endpoint,)),
                         initial_yaws_rad=(0.3, -1.0, 2.0))
    return loop, transport, World(config, transport)


def _published(world):
    """One publish of the world, caught at its publishers: {vehicle: VehicleStateMsg}, TruthMsg."""
    states, truth = {}, []
    for i, out in world._state_out.items():
        out.put = lambda payload, i=i: states.__setitem__(i, decode(payload, VehicleStateMsg))
    world._truth_out.put = lambda payload: truth.append(decode(payload, TruthMsg))
    world._publish()
    return states, truth[0]


def test_world_sends_each_agent_its_odometry_frame_and_truth_only_to_world_truth(loopback_router):
    loop, transport, world = _local_world(loopback_router, "local")
    try:
        world.physics.step(0.1)
        states, truth = _published(world)
        frames = LocalFrames.seeded(3, 5.0, seed=11, dimension=3)
        for i, state in states.items():
            yaw = frames.yaws_rad[i]
            c, s = math.cos(yaw), math.sin(yaw)
            rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            true_position = np.array(truth.positions_m[i])
            # what the agent is told is the truth seen from its odometry frame, and differs from the truth
            assert np.allclose(state.position_m, rz.T @ (true_position - frames.origins_m[i]), atol=1e-9)
            assert np.linalg.norm(np.array(state.position_m) - true_position) > 1e-3
            told, true = _rotation_wxyz(state.quaternion_wxyz), _rotation_wxyz(truth.quaternions_wxyz[i])
            assert np.allclose(told, rz.T @ true, atol=1e-9)  # yaw off by the seeded offset ...
            assert np.isclose(told[2, 2], true[2, 2]) and np.allclose(told[2], true[2], atol=1e-9)  # ... gravity true
            true_yaw = math.atan2(true[1, 0], true[0, 0])
            told_yaw = math.atan2(told[1, 0], told[0, 0])
            assert abs(math.remainder(true_yaw - told_yaw - yaw, 2 * math.pi)) < 1e-9
        # a setpoint is read in the vehicle's odometry frame
        world._take_one_command(1, CommandMsg(agent=1, step=0, time_s=0.0, velocity_world_mps=(1.0, 0.0, 0.0)))
        applied, _ = world._velocities[1]
        yaw = frames.yaws_rad[1]
        assert np.allclose(applied, (math.cos(yaw), math.sin(yaw), 0.0))
    finally:
        world.close()
        transport.close()
        loop.close()


def test_shared_frame_reports_the_truth(loopback_router):
    loop, transport, world = _local_world(loopback_router, "shared")
    try:
        states, truth = _published(world)
        for i, state in states.items():
            assert list(state.position_m) == list(truth.positions_m[i])
            assert list(state.quaternion_wxyz) == list(truth.quaternions_wxyz[i])
    finally:
        world.close()
        transport.close()
        loop.close()


TRUTH_WORDS = re.compile(r"world_truth|TruthMsg|/truth\b|truth\(")


def agent_side_truth_reads(root: Path) -> list[str]:
    """Every line of agent/ (and the perception it runs) that names the truth key or its message."""
    found = []
    for folder in ("agent", "perception"):
        for path in sorted((root / folder).rglob("*.py")):
            for n, line in enumerate(path.read_text().splitlines(), 1):
                if TRUTH_WORDS.search(line):
                    found.append(f"{path.relative_to(root)}:{n}: {line.strip()}")
    return found


def test_agent_code_reads_no_truth_key(tmp_path):
    assert agent_side_truth_reads(ROOT) == []
    # the search finds one when there is one
    (tmp_path / "agent").mkdir()
    (tmp_path / "agent" / "cheat.py").write_text("sub = t.subscribe(keys.world_truth())\n")
    assert agent_side_truth_reads(tmp_path) == ["agent/cheat.py:1: sub = t.subscribe(keys.world_truth())"]


def test_one_vehicles_attitude_in_odometry_is_the_batch_one():
    """The camera messages' attitude at exposure goes through the same yaw offset as the state's."""
    frames = LocalFrames.seeded(4, 5.0, seed=3)
    rng = np.random.default_rng(0)
    quaternions = rng.normal(size=(4, 4))
    quaternions /= np.linalg.norm(quaternions, axis=1, keepdims=True)
    _, _, batch = frames.states_in_odometry(np.zeros((4, 3)), np.zeros((4, 3)), quaternions)
    for i in range(4):
        assert np.allclose(frames.quaternion_in_odometry(i, quaternions[i]), batch[i], atol=1e-12)
