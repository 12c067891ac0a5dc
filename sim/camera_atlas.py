"""Several cameras drawn side by side into one offscreen framebuffer and read back in one go (one pass per batch)."""

from __future__ import annotations

import math

import mujoco
import numpy as np

ATLAS_COLUMNS = 4  # slots per row: 4 x 2 slots of 320 x 240 are 1280 x 480 pixels
ATLAS_ROWS = 2
MAX_GEOMS = 10_000  # as mujoco.Renderer's scene


class CameraAtlas:
    """An offscreen framebuffer of ATLAS_COLUMNS x ATLAS_ROWS camera-sized slots with its own GL context; close() it.

    Each camera is drawn into its own slot (mjr_render with that slot as the viewport), then one mjr_readPixels reads
    every slot: the per-frame readback and the GL flush it waits for are paid once per batch. Issue 35 measured
    6.1 -> 5.3 ms of CPU per 320x240 frame for 7 cameras (llvmpipe). Slot 0 is pixel for pixel what mujoco.Renderer
    draws; in the others the rasteriser's arithmetic at another viewport offset moves a few pixels by one level
    (tests/sim/test_camera_atlas.py: at most 1 of 255, the same markers found at the same bearings to 1e-4 rad).
    """

    def __init__(self, model: mujoco.MjModel, width_px: int, height_px: int, columns: int = ATLAS_COLUMNS,
                 rows: int = ATLAS_ROWS, *, sky: bool = True) -> None:
        self.model = model
        self.width_px, self.height_px = int(width_px), int(height_px)
        self.columns, self.rows = int(columns), int(rows)
        width, height = self.columns * self.width_px, self.rows * self.height_px
        # the offscreen buffer is sized from the model when the context is made (a rendering-only setting)
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self._gl: mujoco.GLContext | None = mujoco.GLContext(width, height)
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._scene = mujoco.MjvScene(model=model, maxgeom=MAX_GEOMS)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = int(sky)  # False: a black background
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._slots = [mujoco.MjrRect((k % self.columns) * self.width_px, (k // self.columns) * self.height_px,
                                      self.width_px, self.height_px) for k in range(self.columns * self.rows)]

    @property
    def slots(self) -> int:
        return len(self._slots)

    def render(self, data: mujoco.MjData, camera_ids: list[int]) -> list[np.ndarray]:
        """(H, W, 3) uint8 RGB of each MuJoCo camera id at data's current state, in order (rows top to bottom)."""
        if self._gl is None:
            raise RuntimeError("CameraAtlas is closed")
        images: list[np.ndarray] = []
        w, h = self.width_px, self.height_px
        for start in range(0, len(camera_ids), self.slots):
            batch = camera_ids[start:start + self.slots]
            self._gl.make_current()
            for slot, camera_id in zip(self._slots, batch):
                self._camera.fixedcamid = int(camera_id)
                mujoco.mjv_updateScene(self.model, data, self._option, None, self._camera,
                                       mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
                mujoco.mjr_render(slot, self._scene, self._context)
            columns, rows = min(len(batch), self.columns), math.ceil(len(batch) / self.columns)
            pixels = np.empty((rows * h, columns * w, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(pixels, None, mujoco.MjrRect(0, 0, columns * w, rows * h), self._context)
            for k in range(len(batch)):  # OpenGL's rows run bottom to top
                x, y = (k % self.columns) * w, (k // self.columns) * h
                images.append(np.ascontiguousarray(pixels[y:y + h, x:x + w][::-1]))
        return images

    def close(self) -> None:
        if self._gl is not None:
            self._gl.make_current()
            self._context.free()
            self._gl.free()
            self._gl = None
