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
JOIN_TIMEOUT_S = 10.0   # close(): the step in flight (tens of ms) and the renderers' release


class CameraRenderThread:
    """Draws the cameras of one world step at a time from a copy of its MjData, on a thread with its own CameraRig.

    MuJoCo's drawing (mjr_render, mjr_readPixels) releases the GIL, so the world's main thread steps physics meanwhile.
    The main thread copies the state at the exposure step (submit: mj_copyData into the one snapshot this thread reads)
    and never touches the snapshot while a step is in flight; at most one step is in flight: submit returns False,
    drawing nothing, while the previous one is still being drawn (the caller counts those exposures as dropped).
    `deliver(payload, images, render_s)` runs on this thread once the images are read back (each (H, W, 3) uint8 RGB,
    in the order of the camera ids given). An error on the thread is raised by the next submit or by close().
    Close it to release its renderers (closed in the thread that made their GL context).
    """

    def __init__(self, world: PhysicsWorld, width_px: int, height_px: int, deliver: Deliver) -> None:
        self._model = world.model
        self._snapshot = mujoco.MjData(world.model)
        self._deliver = deliver
        self._jobs: queue.Queue = queue.Queue(maxsize=1)
        self._idle = threading.Event()
        self._started = threading.Event()
        self._error: BaseException | None = None
        self._owner_tid = threading.get_native_id()  # the world's main thread: its CPU class is this thread's too
        self._class: tuple[int, int] | None = None
        self._thread = threading.Thread(target=self._run, args=(world, width_px, height_px),
                                        name="camera-render", daemon=True)
        self._thread.start()
        if not self._started.wait(START_TIMEOUT_S):
            raise RuntimeError(f"the camera render thread made no GL context in {START_TIMEOUT_S:.0f} s")
        self._raise_error()
        self._idle.set()

    @property
    def busy(self) -> bool:
        """Whether a step's exposures are still being drawn."""
        return not self._idle.is_set()

    def submit(self, data: mujoco.MjData, camera_ids: list[int], payload: Any) -> bool:
        """Draw camera_ids at data's state now (copied before returning); False, nothing drawn, while busy."""
        self._raise_error()
        if not self._idle.is_set():
            return False
        self._idle.clear()
        self._capture(data)
        self._jobs.put((list(camera_ids), payload))
        return True

    def _capture(self, data: mujoco.MjData) -> None:
        """The state to draw, copied while this thread is idle: it never reads the MjData mj_step writes."""
        mujoco.mj_copyData(self._snapshot, self._model, data)

    def wait_idle(self, timeout_s: float = JOIN_TIMEOUT_S) -> bool:
        """Wait until the step in flight (if any) is delivered; False when timeout_s passed first."""
        return self._idle.wait(timeout_s)

    def _run(self, world: PhysicsWorld, width_px: int, height_px: int) -> None:
        try:
            rig = CameraRig(world, width_px, height_px)  # its GL contexts are made, and current, in this thread
        except BaseException as error:  # noqa: BLE001 - handed to the main thread, which raises it
            self._error = error
            self._started.set()
            return
        self._started.set()
        try:
            while (job := self._jobs.get()) is not None:
                camera_ids, payload = job
                self._follow_owner_class()
                try:
                    started = time.perf_counter()
                    images = rig.images_at(self._snapshot, camera_ids)
                    self._deliver(payload, images, time.perf_counter() - started)
                except BaseException as error:  # noqa: BLE001 - the next submit raises it
                    self._error = error
                finally:
                    self._idle.set()
        finally:
            rig.close()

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
        """Finish the step in flight, release the renderers on their thread and join it."""
        if self._thread.is_alive():
            self._jobs.put(None)
            self._thread.join(JOIN_TIMEOUT_S)
        self._raise_error()
