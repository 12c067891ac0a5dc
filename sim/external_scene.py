"""The external world's cameras (sensing.mode = "vision" with world.vehicles = "external"): a MuJoCo scene of the
vehicles posed from their reported states, each robot's cameras rendered from its reported pose."""

from __future__ import annotations

import mujoco
import numpy as np

from sim.camera_publisher import CameraPublisher
from sim.world_config import WorldConfig
from transport.keys import Keys
from transport.session import Transport


class ExternalScene:
    """The vehicles' bodies and markers in a MuJoCo model that is never stepped: `pose()` puts each where its
    autopilot last reported it, `publish_due()` renders and publishes the robots due to expose (CameraPublisher),
    each frame stamped with the report's instant on that autopilot's clock.

    What it does not model: the image is the scene at the report's pose, so there is no motion blur and no rolling
    shutter, and the exposure's latency is the report's (the agent's telemetry round trip to the world), not a
    camera's; the lighting and scenery are the simulated world's.
    """

    def __init__(self, config: WorldConfig, transport: Transport, keys: Keys) -> None:
        from sim.world_process import build_physics  # the simulated world's model of the same scenario

        self.physics = build_physics(config)
        model = self.physics.model
        if any(model.jnt_type[model.body_jntadr[b]] != mujoco.mjtJoint.mjJNT_FREE for b in self.physics.body_ids):
            raise ValueError("external vehicles in vision mode are quadrotors (a free joint each)")
        self._qpos = np.array([model.jnt_qposadr[model.body_jntadr[b]] for b in self.physics.body_ids], dtype=np.int64)
        self.cameras = CameraPublisher(self.physics, config, transport, keys)

    def pose(self, positions_m: np.ndarray, quaternions_wxyz: np.ndarray) -> None:
        """Every body at its reported position (N, 3) and attitude (N, 4), then the cameras with them."""
        qpos = self.physics.data.qpos
        for k in range(3):
            qpos[self._qpos + k] = positions_m[:, k]
        for k in range(4):
            qpos[self._qpos + 3 + k] = quaternions_wxyz[:, k]
        mujoco.mj_kinematics(self.physics.model, self.physics.data)
        mujoco.mj_camlight(self.physics.model, self.physics.data)

    def publish_due(self, step: int, time_s: float, clocks_s: list[float], fresh: np.ndarray) -> int:
        """Expose every fresh vehicle due at `step` (a vehicle out of the volume has no pose to render from)."""
        published = 0
        for i in range(len(clocks_s)):
            if fresh[i] and self.cameras.config.exposes(i, step):
                self.cameras.publish(i, step, time_s, clocks_s[i])
                published += 1
        return published

    def close(self) -> None:
        self.cameras.close()
        self.physics.close()
