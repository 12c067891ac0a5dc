"""A chessboard in front of a pinhole camera of known K, rendered from many poses: views to calibrate a camera
from (`zenflock calibrate`), with the truth to check what calibration recovers."""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from control.camera_model import Intrinsics


@dataclass(frozen=True)
class ChessboardScene:
    """columns x rows inner corners of squares square_m wide, on a white plate with a margin of one square;
    a camera of vertical field of view fovy_deg rendering width_px x height_px."""

    columns: int = 9
    rows: int = 6
    square_m: float = 0.025
    width_px: int = 480
    height_px: int = 360
    fovy_deg: float = 50.0

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_vertical_fov(self.fovy_deg, self.width_px, self.height_px)


def chessboard_mjcf(scene: ChessboardScene) -> str:
    """The board (a mocap body: its squares in its x-y plane, facing +z) and a camera at the origin looking along
    world +x, flat emissive colours so the render is black and white only."""
    squares_x, squares_y, s = scene.columns + 1, scene.rows + 1, scene.square_m
    half_w, half_h = (squares_x + 2) * s / 2, (squares_y + 2) * s / 2
    geoms = [f'<geom type="box" size="{half_w} {half_h} 0.001" pos="0 0 -0.001" material="white"/>']
    for i in range(squares_x):
        for j in range(squares_y):
            if (i + j) % 2 == 0:
                x, y = (i - squares_x / 2 + 0.5) * s, (j - squares_y / 2 + 0.5) * s
                geoms.append(f'<geom type="box" size="{s / 2} {s / 2} 0.0005" pos="{x} {y} 0.0001" material="black"/>')
    return f"""<mujoco>
  <visual><global offwidth="{scene.width_px}" offheight="{scene.height_px}"/><headlight ambient="1 1 1" diffuse="0 0 0"
    specular="0 0 0"/><quality shadowsize="0"/></visual>
  <asset>
    <material name="white" rgba="1 1 1 1" emission="1" specular="0" shininess="0"/>
    <material name="black" rgba="0 0 0 1" emission="0" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <camera name="cam" pos="0 0 0" xyaxes="0 -1 0 0 0 1" fovy="{scene.fovy_deg}"/>
    <body name="board" mocap="true">{''.join(geoms)}</body>
  </worldbody>
</mujoco>"""


def _rotation(roll_rad: float, pitch_rad: float, yaw_rad: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (math.cos(roll_rad), math.sin(roll_rad), math.cos(pitch_rad), math.sin(pitch_rad),
                              math.cos(yaw_rad), math.sin(yaw_rad))
    rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return rz @ ry @ rx


def render_chessboard_views(scene: ChessboardScene, views: int, rng: np.random.Generator) -> list[np.ndarray]:
    """`views` (H, W, 3) uint8 RGB renders of the board 0.35-0.6 m in front of the camera, tilted up to ~35 deg and
    shifted about the image, facing the camera."""
    model = mujoco.MjModel.from_xml_string(chessboard_mjcf(scene))
    data = mujoco.MjData(model)
    facing = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0]]).T  # columns: board x, y, z (z to the camera)
    images = []
    with mujoco.Renderer(model, scene.height_px, scene.width_px) as renderer:
        for _ in range(views):
            distance = rng.uniform(0.35, 0.6)
            tilt = _rotation(*rng.uniform(-0.6, 0.6, size=2), rng.uniform(-0.3, 0.3))
            rotation = facing @ tilt
            data.mocap_pos[0] = (distance, rng.uniform(-0.4, 0.4) * distance, rng.uniform(-0.25, 0.25) * distance)
            quaternion = np.zeros(4)
            mujoco.mju_mat2Quat(quaternion, rotation.ravel())
            data.mocap_quat[0] = quaternion
            mujoco.mj_forward(model, data)
            renderer.update_scene(data, camera="cam")
            images.append(renderer.render().copy())
    return images
