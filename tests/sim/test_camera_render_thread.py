"""Realtime vision draws each step's exposures on a render thread (sim/camera_render_thread.py) while physics goes on:
the frames it publishes are the synchronous path's, pixel for pixel and stamp for stamp, and exposures due while it
is still drawing are counted, never silently lost."""

import os
import threading

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from sim.camera_publisher import CameraPublisher
from sim.camera_render_thread import DEPTH as RENDER_DEPTH
from sim.camera_render_thread import CameraRenderThread
from sim.cameras import CameraRig
from sim.target import TargetSpec
from sim.world_config import WorldConfig
from sim.world_process import World
from transport.messages import CameraMsg, decode

from tests.sim.test_world_stamps import _Transport

POSITIONS_M = ((0.0, 0.0, 2.0), (3.0, 0.0, 2.0), (0.0, 3.0, 2.0))


def _world(every_steps: int, threaded: bool = True, depth: int = RENDER_DEPTH) -> tuple[World, _Transport]:
    config = WorldConfig(swarm="threads", vehicle="quadrotor", initial_positions_m=POSITIONS_M,
                         neighbours=((1, 2), (0, 2), (0, 1)), sensing="vision", camera_every_steps=every_steps,
                         lockstep=False, target=TargetSpec(path="circle", center_m=(1.0, 1.0), radius_m=1.0,
                                                           every_steps=1))
    transport = _Transport()
    world = World(config, transport)
    world._started = True
    if threaded:
        world.cameras.render_on_thread(depth)  # as World.run does in realtime
    for i in range(len(POSITIONS_M)):  # moving and turning: each step's state differs from the next
        world.physics.set_velocity_command(i, np.array([0.6, -0.4 * i, 0.1]), 0.5 + 0.3 * i)
    return world, transport


def _step(world: World) -> None:
    world._step_physics(world.config.control_period_s)
    world.step_index += 1


def _frames(transport: _Transport) -> list[CameraMsg]:
    return sorted((decode(p, CameraMsg) for key, sent in transport.sent.items() if key.endswith("/camera")
                   for p in sent), key=lambda m: (m.step, m.agent))


def _threaded_and_synchronous_frames(every_steps: int, stepped: threading.Event | None = None
                                     ) -> tuple[list[CameraMsg], list[CameraMsg]]:
    """Six steps of two equal worlds, one drawing on its render thread while it steps on, one synchronously; each
    world's frames. `stepped` is set once the threaded world has stepped past the exposure (cleared before it)."""
    (threaded, threaded_out), (synchronous, synchronous_out) = _world(every_steps), _world(every_steps, False)
    try:
        for _ in range(6):
            for world in (threaded, synchronous):
                if stepped is not None:
                    stepped.clear()
                world._publish()
                _step(world)  # the render thread draws step k while this steps physics on to k + 1
                if stepped is not None:
                    stepped.set()
                threaded.cameras.wait_rendered()
        assert threaded.cameras.exposures_dropped == 0
        assert threaded.cameras.frames == synchronous.cameras.frames
    finally:
        render_thread = threaded.cameras._render_thread._thread
        threaded.close()
        synchronous.close()
    assert not render_thread.is_alive()  # closed, its renderers released in it
    return _frames(threaded_out), _frames(synchronous_out)


def _same(got: list[CameraMsg], expected: list[CameraMsg]) -> bool:
    """The same exposures, stamps and pixels."""
    return ([(m.agent, m.step, m.time_s, m.quaternion_wxyz, m.vehicle_time_s, m.target_k) for m in got]
            == [(m.agent, m.step, m.time_s, m.quaternion_wxyz, m.vehicle_time_s, m.target_k) for m in expected]
            and all([i.rgb for i in a.images] == [i.rgb for i in b.images] for a, b in zip(got, expected)))


@pytest.mark.slow
@pytest.mark.parametrize("every_steps", [1, 3])  # all three cameras in one atlas pass; one camera per step
def test_the_render_thread_publishes_the_synchronous_frames_pixel_for_pixel_with_their_stamps(every_steps):
    got, expected = _threaded_and_synchronous_frames(every_steps)
    assert len(expected) == 6 * 3 // every_steps
    assert len({m.images[0].rgb for m in got}) == len(got)  # the scene moved: no two frames alike
    assert _same(got, expected)


@pytest.mark.slow
def test_control_a_render_thread_drawing_the_live_state_publishes_other_frames(monkeypatch):
    """The broken variant: no copy at the exposure step, the thread reads the MjData physics steps on (here
    deterministically after the next step's physics)."""
    stepped = threading.Event()
    images_at = CameraRig.images_at

    def after_the_step(self, data, camera_ids):
        if threading.current_thread().name == "camera-render":
            stepped.wait(10.0)
        return images_at(self, data, camera_ids)

    monkeypatch.setattr(CameraRig, "images_at", after_the_step)
    monkeypatch.setattr(CameraRenderThread, "_capture", lambda self, slot, data: data)
    got, expected = _threaded_and_synchronous_frames(1, stepped)
    assert not _same(got, expected)
    assert [(m.agent, m.step, m.time_s) for m in got] == [(m.agent, m.step, m.time_s) for m in expected]


def _run_with_a_stuck_render_thread(monkeypatch, depth: int = RENDER_DEPTH) -> tuple[World, _Transport, int]:
    """Step 0's exposures held on the render thread until step 3 (waited for from then on); every vehicle due every
    step. Returns the world, its transport and how many exposures were due."""
    release = threading.Event()
    deliver = CameraPublisher._deliver
    monkeypatch.setattr(CameraPublisher, "_deliver", lambda self, *a: (release.wait(10.0), deliver(self, *a)))
    world, transport = _world(1, depth=depth)
    due = 0
    for k in range(5):
        if k >= 3:
            release.set()
            world.cameras.wait_rendered()
        world._publish()
        due += len(POSITIONS_M)
        _step(world)
    world.cameras.wait_rendered()
    world._publish_status(final=True)
    return world, transport, due


def _accounted(world: World, transport: _Transport, due: int) -> bool:
    """Every exposure due is published or counted as dropped, in the world's status too."""
    return (len(_frames(transport)) + world.status.camera_exposures_dropped == due
            and world.status.camera_exposures_dropped == world.cameras.exposures_dropped)


def test_exposures_due_while_the_render_thread_is_full_are_counted_not_drawn(monkeypatch):
    world, transport, due = _run_with_a_stuck_render_thread(monkeypatch)
    try:
        assert RENDER_DEPTH == 2
        # step 1 waits in the second slot while step 0 is drawn; step 2 finds both taken
        assert [m.step for m in _frames(transport)] == [0] * 3 + [1] * 3 + [3] * 3 + [4] * 3
        assert world.cameras.exposures_dropped == 3
        assert _accounted(world, transport, due)
    finally:
        world.close()


def _late_step_drawn(depth: int, monkeypatch) -> bool:
    """Whether the exposures due while one step is still drawn (a step drawn late: the machine busy) are drawn."""
    world, transport, _ = _run_with_a_stuck_render_thread(monkeypatch, depth)
    try:
        return 1 in {m.step for m in _frames(transport)} and world.cameras.exposures_dropped == 3
    finally:
        world.close()


def test_an_exposure_due_while_a_step_is_drawn_waits_in_the_second_slot(monkeypatch):
    assert _late_step_drawn(RENDER_DEPTH, monkeypatch)


def test_control_a_render_thread_of_one_slot_drops_it(monkeypatch):
    """The broken variant (the thread before issue 35): one step in flight, the next exposure dropped."""
    assert not _late_step_drawn(1, monkeypatch)


def test_control_a_render_thread_that_skips_without_counting_fails_the_account(monkeypatch):
    submit = CameraRenderThread.submit
    monkeypatch.setattr(CameraRenderThread, "submit",  # the broken variant: a busy thread's exposures silently lost
                        lambda self, *a: True if self.busy else submit(self, *a))
    world, transport, due = _run_with_a_stuck_render_thread(monkeypatch)
    try:
        assert not _accounted(world, transport, due)
    finally:
        world.close()


def _draws_before_the_run(monkeypatch) -> list[int]:
    """How many cameras each draw the render thread made before its constructor returned (no step submitted)."""
    draws = []
    images_at = CameraRig.images_at

    def counted(self, data, camera_ids):
        if threading.current_thread().name == "camera-render":
            draws.append(len(camera_ids))
        return images_at(self, data, camera_ids)

    monkeypatch.setattr(CameraRig, "images_at", counted)
    world, _ = _world(1)
    try:
        return list(draws)
    finally:
        world.close()


def _warmed_up(monkeypatch) -> bool:
    """llvmpipe compiles its shaders on a context's first draws: the atlas (several cameras) and the lone renderer
    (one) are drawn once before the first step, not in it."""
    return _draws_before_the_run(monkeypatch) == [len(POSITIONS_M), 1]


def test_the_render_thread_draws_every_camera_both_ways_before_the_run(monkeypatch):
    assert _warmed_up(monkeypatch)


def test_control_a_render_thread_without_its_warm_up_fails_the_check(monkeypatch):
    monkeypatch.setattr(CameraRenderThread, "_warm_up", lambda self, rig: None)
    assert not _warmed_up(monkeypatch)
