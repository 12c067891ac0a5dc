"""A world of batched vehicles publishes from arrays and takes velocity batches in as arrays: the same bytes on every
key and the same counters, setpoints and motion as its per-struct, per-command reference path."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import msgspec
import numpy as np
import pytest

from sim.world_config import WorldConfig
from sim.world_process import World
from transport.messages import CommandBatchMsg, CommandMsg

COUNT = 12
BATCHES = ((0, 4), (5, 9))  # vehicles 10 and 11 are served one by one


class _Inbox:
    def drain(self) -> list:
        return []


class _Publisher:
    def __init__(self, key: str, sent: list) -> None:
        self.key, self.sent = key, sent

    def put(self, payload: bytes) -> None:
        self.sent.append((self.key, payload))


class _Transport:
    """What the world asks of a transport, keeping every put in order."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

    def subscribe(self, key, **_):
        return _Inbox()

    poll = watch_liveliness = subscribe

    def publisher(self, key: str) -> _Publisher:
        return _Publisher(key, self.sent)


def _config(seed: int = 3, **overrides) -> WorldConfig:
    rng = np.random.default_rng(1)
    positions = tuple((float(x), float(y), 1.0) for x, y in rng.uniform(-4.0, 4.0, (COUNT, 2)))
    neighbours = tuple(tuple(int(j) for j in rng.choice([j for j in range(COUNT) if j != i], size=3 + i % 3,
                                                        replace=False)) for i in range(COUNT))
    values = dict(swarm="batches", vehicle="point", initial_positions_m=positions, neighbours=neighbours,
                  range_pairs=frozenset({(0, neighbours[0][0]), (min(4, neighbours[4][1]), max(4, neighbours[4][1]))}),
                  bearing_noise_rad=0.01, range_noise_rel=0.02, seed=seed, physics_hz=200.0, duration_s=2.0,
                  vehicle_batches=BATCHES)
    return WorldConfig(**{**values, **overrides})


def _world(config: WorldConfig, arrays: bool) -> tuple[World, _Transport]:
    transport = _Transport()
    world = World(config, transport)
    if not arrays:
        world._arrays = None  # the reference: every message built as a struct and encoded
    return world, transport


def _commands(step: int, time_s: float, rng: np.random.Generator) -> list[CommandBatchMsg]:
    return [CommandBatchMsg(first=first, last=last, commands=[
        CommandMsg(agent=i, step=step, time_s=time_s, velocity_world_mps=tuple(rng.uniform(-1.0, 1.0, 3).tolist()))
        for i in range(first, last + 1)]) for first, last in BATCHES]


def _run(config: WorldConfig, arrays: bool, steps: int = 12) -> list[tuple[str, bytes]]:
    world, transport = _world(config, arrays)
    try:
        rng = np.random.default_rng(4)
        world._publish(clock=False)  # an announcement before the start: its own noise generator
        world._started = True
        for k in range(steps):
            world._publish()
            for batch in _commands(k, world.physics.time_s, rng):
                world._take_batch(batch) if arrays else world._take_commands_one_by_one(batch)
            world._apply_velocities()
            world.physics.step(config.control_period_s)
            world.step_index += 1
        world._publish(clock=False)
        return transport.sent
    finally:
        world.close()


@pytest.mark.parametrize("overrides", [{}, {"frame": "local", "dimension": 2}, {"track_closest_pair": True},
                                       {"lockstep": False}, {"vehicle": "quadrotor"}, {"vehicle": "omni"}])
def test_the_array_path_puts_the_struct_path_s_bytes_on_every_key(overrides):
    fast, reference = _run(_config(**overrides), arrays=True), _run(_config(**overrides), arrays=False)
    assert [key for key, _ in fast] == [key for key, _ in reference]
    assert {key.split("/")[2] for key, _ in fast} >= {"batch", "vehicle", "world"}
    assert fast == reference


def test_the_comparison_sees_another_seed_s_noise():
    """Control: the same comparison between two seeds' noise fails."""
    assert _run(_config(seed=3), arrays=True, steps=2) != _run(_config(seed=4), arrays=False, steps=2)


def test_a_velocity_batch_is_counted_and_applied_as_one_by_one():
    """Rejected (another schema version, outside the batch's span), late (lockstep) and repeated setpoints alike."""
    config = _config()
    worlds = [_world(config, arrays=True)[0], _world(config, arrays=True)[0]]
    try:
        rng = np.random.default_rng(5)
        for world in worlds:
            world._started, world.step_index = True, 5
        commands = []
        for _ in range(40):
            agent = int(rng.integers(0, 7))  # 5 and 6 are outside batch 0-4
            velocity = tuple(rng.uniform(-1.0, 1.0, 3).tolist())
            commands.append(CommandMsg(v=1 if rng.random() < 0.85 else 2, agent=agent, step=int(rng.integers(3, 8)),
                                       time_s=0.1, velocity_world_mps=velocity, yaw_rate_rps=float(rng.normal())))
        batch = msgspec.msgpack.decode(msgspec.msgpack.encode(CommandBatchMsg(first=0, last=4, commands=commands)),
                                       type=CommandBatchMsg)
        worlds[0]._take_velocity_batch(batch)
        worlds[1]._take_commands_one_by_one(batch)
        fast, reference = worlds
        assert reference.status.rejected > 0 and reference.status.late_commands > 0  # both kinds were exercised
        assert fast.status == reference.status
        assert fast._velocities == reference._velocities
        for name in ("_commanded_step", "_holding", "_last_cmd_s"):
            assert np.array_equal(getattr(fast, name), getattr(reference, name)), name
        for world in worlds:
            world._apply_velocities()
            world.physics.step(0.5)
        assert np.array_equal(fast.physics.positions_m(), reference.physics.positions_m())
    finally:
        for world in worlds:
            world.close()
