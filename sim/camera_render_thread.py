"""Realtime vision: one step's camera exposures drawn on a thread of their own (own GL context) while physics goes on."""

from __future__ import annotations

import os
import queue
import threading
import time
from typing import Any, Callable

import mujoco
import numpy as np

from sim.cameras import CameraRig
from sim.physics import PhysicsWorld

Deliver = Callable[[Any, list[np.ndarray], float], None]  # (the submitter's payload, images, render wall s)
START_TIMEOUT_S = 30.0  # making an EGL context and the first MjrContext takes ~0.1-1 s; a stuck driver must not hang
JOIN_TIMEOUT_S = 10.0   # close(): the steps in flight (tens of ms each) and the renderers' release
# steps in flight at once (drawn in turn): one drawn, the next waiting in its own copy of the state. At 25 Hz every
# vehicle exposes every step and drawing them takes 70-80 % of a step on a quiet machine: a second slot absorbs a
# step drawn late (the machine busy) instead of dropping the next one
DEPTH = 2


class CameraRenderThread:
    """Draws the cameras of world steps from copies of their MjData, in order, on a thread with its own CameraRig.

    MuJoCo's drawing (mjr_render, mjr_readPixels) releases the GIL, so the world's main thread steps physics meanwhile.
    The main thread copies the state at the exposure step (submit: mj_copyData into a free snapshot of `depth`) and
    never touches a snapshot while its step is in flight; at most `depth` steps are in flight (one drawn, the others
    queued): submit returns False, drawing nothing, while all are (`full`; the caller counts those exposures as dropped).
    `deliver(payload, images, render_s)` runs on this thread once the images are read back (each (H, W, 3) uint8 RGB,
    in the order of the camera ids given). An error on the thread is raised by the next submit or by close().
    Close it to release its renderers (closed in the thread that made their GL context).
    """

    def __init__(self, world: PhysicsWorld, width_px: int, height_px: int, deliver: Deliver,
                 depth: int = DEPTH, *, sky: bool = True) -> None:
        if depth < 1:
            raise ValueError(f"depth must be >= 1: got {depth}")
        self._model = world.model
        self._free = [mujoco.MjData(world.model) for _ in range(depth)]  # snapshots no step in flight holds
        self._in_flight = 0
        self._changed = threading.Condition()  # guards _free and _in_flight
        self._deliver = deliver
        self._jobs: queue.Queue = queue.Queue()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._owner_tid = threading.get_native_id()  # the world's main thread: its CPU class is this thread's too
        self._class: tuple[int, int] | None = None
        mujoco.mj_copyData(self._free[0], self._model, world.data)  # the warm-up's state (_warm_up)
        self._thread = threading.Thread(target=self._run, args=(world, width_px, height_px, sky),
                                        name="camera-render", daemon=True)
        self._thread.start()
        if not self._started.wait(START_TIMEOUT_S):
            raise RuntimeError(f"the camera render thread made no GL context in {START_TIMEOUT_S:.0f} s")
        self._raise_error()

    @property
    def busy(self) -> bool:
        """Whether a step's exposures are still being drawn (or wait to be)."""
        return self._in_flight > 0

    @property
    def full(self) -> bool:
        """Whether `depth` steps are in flight: a step submitted now is not drawn."""
        return not self._free

    def submit(self, data: mujoco.MjData, camera_ids: list[int], payload: Any) -> bool:
        """Draw camera_ids at data's state now (copied before returning); False, nothing drawn, while full."""
        self._raise_error()
        with self._changed:
            if not self._free:
                return False
            slot = self._free.pop()
            self._in_flight += 1
        self._jobs.put((slot, self._capture(slot, data), list(camera_ids), payload))
        return True

    def _capture(self, slot: mujoco.MjData, data: mujoco.MjData) -> mujoco.MjData:
        """The state to draw: data copied into `slot`, a snapshot no step in flight holds (the thread never reads the
        MjData mj_step writes)."""
        mujoco.mj_copyData(slot, self._model, data)
        return slot

    def wait_idle(self, timeout_s: float = JOIN_TIMEOUT_S) -> bool:
        """Wait until every step in flight is delivered; False when timeout_s passed first."""
        with self._changed:
            return self._changed.wait_for(lambda: self._in_flight == 0, timeout_s)

    def wait_room(self, timeout_s: float) -> bool:
        """Wait until a step can be submitted (not `full`); False when timeout_s passed first."""
        with self._changed:
            return self._changed.wait_for(lambda: bool(self._free), timeout_s)

    def _run(self, world: PhysicsWorld, width_px: int, height_px: int, sky: bool) -> None:
        try:
            rig = CameraRig(world, width_px, height_px, sky=sky)  # its GL contexts are made, and current, in this thread
        except BaseException as error:  # noqa: BLE001 - handed to the main thread, which raises it
            self._error = error
            self._started.set()
            return
        try:
            self._warm_up(rig)
        except BaseException as error:  # noqa: BLE001 - handed to the main thread, which raises it
            self._error = error
        self._started.set()
        try:
            while (job := self._jobs.get()) is not None:
                slot, state, camera_ids, payload = job
                self._follow_owner_class()
                try:
                    started = time.perf_counter()
                    images = rig.images_at(state, camera_ids)
                    self._deliver(payload, images, time.perf_counter() - started)
                except BaseException as error:  # noqa: BLE001 - the next submit raises it
                    self._error = error
                finally:
                    with self._changed:
                        self._free.append(slot)
                        self._in_flight -= 1
                        self._changed.notify_all()
        finally:
            rig.close()

    def _warm_up(self, rig: CameraRig) -> None:
        """Draw every camera once, before the run, both ways a step may be drawn (several in the atlas, one alone):
        llvmpipe compiles its shaders on a context's first draws, and the run's first step took 353 ms instead of
        40 (loaded machine), dropping the exposures of the steps after it."""
        ids = [int(i) for ids in rig.camera_ids_by_vehicle for i in ids]
        rig.images_at(self._free[0], ids)
        rig.images_at(self._free[0], ids[:1])

    def _follow_owner_class(self) -> None:
        """Take the world's main thread's scheduling class (a realtime run puts it in SCHED_RR after this thread
        started, deploy/run/scheduling.py): the cameras are the simulated hardware as much as the physics is, and a
        normal-class render thread waits in the run queue behind the agents. Left as it is where the OS refuses."""
        try:
            wanted = (os.sched_getscheduler(self._owner_tid), os.sched_getparam(self._owner_tid).sched_priority)
            if wanted != self._class:
                self._class = wanted
                os.sched_setscheduler(0, wanted[0], os.sched_param(wanted[1]))  # 0: this thread
        except OSError:
            pass

    def _raise_error(self) -> None:
        if self._error is not None:
            error, self._error = self._error, None
            raise RuntimeError(f"camera render thread failed: {error!r}") from error

    def close(self) -> None:
        """Finish the steps in flight, release the renderers on their thread and join it."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join(JOIN_TIMEOUT_S)
        self._raise_error()
