"""MuJoCo world for collaborative carrying: three omni bases with prismatic arms grasping an object, push, obstacle."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from control.carry_geometry import base_position_targets, rotation_z
from sim.mjcf_builder import STANDARD_GRAVITY_MPS2
from sim.omni_base import OmniBaseParams, omni_base_mjcf, omni_drive


@dataclass(frozen=True)
class CarryWorldParams:
    """Object, formation and operator parameters (SI). The object starts on a pedestal at object_xy_m.

    side_m: triangle side L; grasp_radius_m: grasp points' distance from the object centre; object_rest_z_m: object
    centre height on the pedestal; start_offset_m / start_yaw_offset_rad: how far the bases start from their vertex
    (outwards) and off their heading; grip_force_max_n: a gripper whose constraint force exceeds this lets go.
    """

    side_m: float = 0.9
    object_xy_m: tuple[float, float] = (0.0, 0.0)
    object_yaw_rad: float = math.pi / 2.0
    object_radius_m: float = 0.14
    object_half_height_m: float = 0.06
    object_mass_kg: float = 2.0
    grasp_radius_m: float = 0.14
    object_rest_z_m: float = 0.40
    start_offset_m: float = 0.2
    start_yaw_offset_rad: float = 0.15
    grip_force_max_n: float = 80.0
    hand_stiffness_n_per_m: float = 400.0
    hand_damping_ns_per_m: float = 80.0
    hand_force_max_n: float = 40.0
    obstacle_xy_m: tuple[float, float] | None = None
    obstacle_radius_m: float = 0.15
    timestep_s: float = 0.002
    base: OmniBaseParams = field(default_factory=OmniBaseParams)

    def __post_init__(self) -> None:
        for name in ("side_m", "object_radius_m", "object_half_height_m", "object_mass_kg", "grasp_radius_m",
                     "object_rest_z_m", "grip_force_max_n", "hand_stiffness_n_per_m", "hand_force_max_n",
                     "obstacle_radius_m", "timestep_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0: got {getattr(self, name)}")
        if self.start_offset_m < 0:
            raise ValueError(f"start_offset_m must be >= 0: got {self.start_offset_m}")
        if not self.grasp_radius_m < self.side_m / math.sqrt(3.0) - 0.1:
            raise ValueError(f"grasp_radius_m must leave the arm >= 0.1 m of reach: got {self.grasp_radius_m} "
                             f"with d = {self.side_m / math.sqrt(3.0):.3f}")

    @property
    def distance_m(self) -> float:
        return self.side_m / math.sqrt(3.0)

    def grasp_points_in_object(self) -> np.ndarray:
        """(3, 3) G^i: towards base i (vertex angle pi/2 + i 2pi/3 in the object frame) at the object's mid-height."""
        angles = math.pi / 2.0 + np.arange(3) * 2.0 * math.pi / 3.0
        return np.column_stack([self.grasp_radius_m * np.cos(angles), self.grasp_radius_m * np.sin(angles),
                                np.zeros(3)])

    def arm_home_in_base(self) -> np.ndarray:
        """EE home in the base frame (x towards the object, z up from the floor) that meets the grasp point."""
        return np.array([self.distance_m - self.grasp_radius_m, 0.0, self.object_rest_z_m])


@dataclass(frozen=True)
class CarryTruth:
    """Ground truth after a step (world ENU, SI)."""

    time_s: float
    base_poses: np.ndarray          # (3, 3) x, y, yaw
    base_velocity_world: np.ndarray  # (3, 3) vx, vy, wz
    wheel_speeds_mps: np.ndarray    # (3, 3) V_1..V_3 per base (eq. 3.2)
    object_position_m: np.ndarray   # (3,)
    object_rpy_rad: np.ndarray      # (3,)
    arm_ee_in_base_m: np.ndarray    # (3, 3) prismatic joint positions = EE in base frame
    grippers_closed: bool
    grip_force_n: np.ndarray        # (3,)
    dropped: bool
    operator_contact: bool
    operator_force_n: np.ndarray = field(default_factory=lambda: np.zeros(3))  # (3,) the hand's force on the object


def _rpy_from_quat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return np.array([roll, pitch, yaw])


def build_carry_mjcf(params: CarryWorldParams) -> str:
    """MJCF of the carrying world, defined at the grasp configuration (connect anchors hold at qpos0)."""
    p = params
    ox, oy = p.object_xy_m
    vertices = base_position_targets(np.array([ox, oy]), p.object_yaw_rad, p.distance_m)
    home = p.arm_home_in_base()
    bodies, actuators = [], []
    for i in range(3):
        yaw = math.atan2(oy - vertices[i, 1], ox - vertices[i, 0])
        b, a = omni_base_mjcf(i, vertices[i], yaw, home, p.base)
        bodies.append(b)
        actuators.append(a)
    pedestal_top = p.object_rest_z_m - p.object_half_height_m
    obstacle = ""
    if p.obstacle_xy_m is not None:
        obstacle = (f'<geom name="obstacle" type="cylinder" size="{p.obstacle_radius_m} 0.4" '
                    f'pos="{p.obstacle_xy_m[0]} {p.obstacle_xy_m[1]} 0.4" rgba="0.8 0.1 0.1 0.6" '
                    f'contype="0" conaffinity="0"/>')
    connects = "".join(f'<connect name="grip{i}" body1="ee{i}" body2="object" anchor="0 0 0" active="false" '
                       f'solref="0.01 1"/>' for i in range(3))
    return f"""<mujoco model="carry">
  <compiler angle="radian"/>
  <option timestep="{p.timestep_s}" gravity="0 0 {-STANDARD_GRAVITY_MPS2}" integrator="implicitfast"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <geom name="floor" type="plane" size="6 6 0.1" rgba="0.6 0.6 0.62 1"/>
    <geom name="pedestal" type="cylinder" size="0.05 {pedestal_top / 2}" pos="{ox} {oy} {pedestal_top / 2}"
          rgba="0.4 0.4 0.4 1"/>
    {obstacle}
    {''.join(bodies)}
    <body name="object" pos="{ox} {oy} {p.object_rest_z_m}" euler="0 0 {p.object_yaw_rad}">
      <freejoint name="object"/>
      <geom type="cylinder" size="{p.object_radius_m} {p.object_half_height_m}" mass="{p.object_mass_kg}"
            rgba="0.9 0.7 0.2 1" friction="0.8 0.01 0.001"/>
    </body>
  </worldbody>
  <equality>{connects}</equality>
  <actuator>{''.join(actuators)}</actuator>
</mujoco>"""


class CarryWorld:
    """Steps the carrying model: set_base_velocity / set_arm_targets / close_grippers / push, then step(n)."""

    def __init__(self, params: CarryWorldParams = CarryWorldParams()) -> None:
        self.params = params
        self.model = mujoco.MjModel.from_xml_string(build_carry_mjcf(params))
        self.data = mujoco.MjData(self.model)
        m = self.model
        jid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, name)  # noqa: E731
        aid = lambda name: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_ACTUATOR, name)  # noqa: E731
        self._base_q = np.array([[m.jnt_qposadr[jid(f"base{i}_{a}")] for a in ("x", "y", "yaw")] for i in range(3)])
        self._base_v = np.array([[m.jnt_dofadr[jid(f"base{i}_{a}")] for a in ("x", "y", "yaw")] for i in range(3)])
        self._arm_q = np.array([[m.jnt_qposadr[jid(f"arm{i}_{a}")] for a in "xyz"] for i in range(3)])
        self._base_act = np.array([[aid(f"base{i}_{a}") for a in ("vx", "vy", "wz")] for i in range(3)])
        self._arm_act = np.array([[aid(f"arm{i}_{a}") for a in "xyz"] for i in range(3)])
        self._obj_q = m.jnt_qposadr[jid("object")]
        self._obj_v = m.jnt_dofadr[jid("object")]
        self._obj_body = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "object")
        self._ee_body = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"ee{i}") for i in range(3)]
        self._eq_data0 = m.eq_data.copy()
        self._base_cmd_body = np.zeros((3, 3))
        self._wheels = np.zeros((3, 3))
        self._grip_force = np.zeros(3)
        self._dropped = False
        self._hand_target: np.ndarray | None = None
        self._hand_until_s = -1.0
        self.reset()

    def reset(self) -> None:
        """Bases start start_offset_m outside their vertices and off their headings; arms home; grippers open."""
        mujoco.mj_resetData(self.model, self.data)
        self.model.eq_data[:] = self._eq_data0
        p = self.params
        q = self.data.qpos
        for i in range(3):
            x, y, yaw = q[self._base_q[i]]
            outward = np.array([x - p.object_xy_m[0], y - p.object_xy_m[1]])
            outward /= np.linalg.norm(outward)
            q[self._base_q[i, 0]] = x + p.start_offset_m * outward[0]
            q[self._base_q[i, 1]] = y + p.start_offset_m * outward[1]
            q[self._base_q[i, 2]] = yaw + p.start_yaw_offset_rad * (1 if i % 2 == 0 else -1)
        self.data.ctrl[self._arm_act.ravel()] = np.tile(p.arm_home_in_base(), 3)
        self.data.eq_active[:] = False
        self._dropped = False
        mujoco.mj_forward(self.model, self.data)

    @property
    def time_s(self) -> float:
        return float(self.data.time)

    def base_velocity_cmd_body(self) -> np.ndarray:
        """(3, 3) the body-frame [vx, vy, wz] commands held now (a copy)."""
        return self._base_cmd_body.copy()

    def arm_targets_in_base_m(self) -> np.ndarray:
        """(3, 3) the arms' EE position targets held now, in each base frame (a copy)."""
        return self.data.ctrl[self._arm_act].copy()

    def set_base_velocity(self, v_body: np.ndarray) -> None:
        """(3, 3) body-frame [vx, vy, wz] commands, held until the next call; the omni drive realises them."""
        self._base_cmd_body = np.asarray(v_body, dtype=float).reshape(3, 3).copy()

    def set_arm_targets(self, ee_in_base_m: np.ndarray) -> None:
        """(3, 3) EE position targets in each base frame for the prismatic servos (clipped to the travel)."""
        self.data.ctrl[self._arm_act.ravel()] = np.asarray(ee_in_base_m, dtype=float).ravel()

    def close_grippers(self, closed: bool = True) -> None:
        """Close (weld by a point constraint at the EE) or open all three grippers."""
        if self._dropped and closed:
            return
        if closed:
            # each gripper grasps where its EE is now: the object-side anchor is the EE in the object frame
            obj_pos = self.data.xpos[self._obj_body]
            obj_rot = self.data.xmat[self._obj_body].reshape(3, 3)
            for i in range(3):
                ee = self.data.xpos[self._ee_body[i]]
                self.model.eq_data[i, 3:6] = obj_rot.T @ (ee - obj_pos)
        self.data.eq_active[:] = closed

    def push(self, dx_m: float, dy_m: float, hold_s: float) -> None:
        """Operator hand: a spring-damper pulls the object to (current xy + (dx, dy)) for hold_s seconds."""
        obj = self.data.qpos[self._obj_q:self._obj_q + 3]
        self._hand_target = np.array([obj[0] + dx_m, obj[1] + dy_m])
        self._hand_until_s = self.time_s + hold_s

    def _apply_controls(self) -> None:
        p = self.params
        q = self.data.qpos
        for i in range(3):
            yaw = q[self._base_q[i, 2]]
            self._wheels[i], v_world = omni_drive(self._base_cmd_body[i], yaw, p.base)
            self.data.ctrl[self._base_act[i]] = v_world
        self.data.xfrc_applied[self._obj_body] = 0.0
        if self._hand_target is not None and self.time_s < self._hand_until_s:
            pos = q[self._obj_q:self._obj_q + 2]
            vel = self.data.qvel[self._obj_v:self._obj_v + 2]
            force = p.hand_stiffness_n_per_m * (self._hand_target - pos) - p.hand_damping_ns_per_m * vel
            norm = float(np.linalg.norm(force))
            if norm > p.hand_force_max_n:
                force *= p.hand_force_max_n / norm
            self.data.xfrc_applied[self._obj_body, :2] = force

    def _grip_forces(self) -> np.ndarray:
        d = self.data
        forces = np.zeros(3)
        rows = np.flatnonzero(d.efc_type[:d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        for i in range(3):
            mine = rows[d.efc_id[rows] == i]
            forces[i] = float(np.linalg.norm(d.efc_force[mine])) if len(mine) else 0.0
        return forces

    def step(self, n_steps: int = 1) -> None:
        """Advance n physics steps with the commands held (drive and hand forces are refreshed once per call).

        A gripper whose constraint force exceeds grip_force_max_n drops the object.
        """
        self._apply_controls()
        for _ in range(n_steps):
            mujoco.mj_step(self.model, self.data)
            if self.data.eq_active.any():
                self._grip_force = self._grip_forces()
                if np.any(self._grip_force > self.params.grip_force_max_n):
                    self.data.eq_active[:] = False
                    self._dropped = True

    def truth(self) -> CarryTruth:
        q, v = self.data.qpos, self.data.qvel
        obj_quat = q[self._obj_q + 3:self._obj_q + 7]
        contact = bool(self._hand_target is not None and self.time_s < self._hand_until_s)
        # the force the hand applied over the last step(), while it still holds the object
        hand_force = self.data.xfrc_applied[self._obj_body, :3].copy() if contact else np.zeros(3)
        return CarryTruth(
            time_s=self.time_s,
            base_poses=q[self._base_q].copy(),
            base_velocity_world=v[self._base_v].copy(),
            wheel_speeds_mps=self._wheels.copy(),
            object_position_m=q[self._obj_q:self._obj_q + 3].copy(),
            object_rpy_rad=_rpy_from_quat(obj_quat),
            arm_ee_in_base_m=q[self._arm_q].copy(),
            grippers_closed=bool(self.data.eq_active.all()),
            grip_force_n=self._grip_force.copy(),
            dropped=self._dropped,
            operator_contact=contact,
            operator_force_n=hand_force,
        )

    def ee_world(self) -> np.ndarray:
        """(3, 3) EE positions in the world, from the arm joints and the base poses (for tests and plots)."""
        t = self.truth()
        return np.stack([np.r_[t.base_poses[i, :2], 0.0] + rotation_z(t.base_poses[i, 2]) @ t.arm_ee_in_base_m[i]
                         for i in range(3)])
