"""What one agent needs to know, built by deploy/ from a scenario (agent/ never reads TOML)."""

from __future__ import annotations

from dataclasses import dataclass, field

from transport.faults import Impairment
from transport.session import SessionConfig


@dataclass(frozen=True)
class CameraLinkSpec:
    """One camera of the camera link (agent.links.camera): a source cv2.VideoCapture opens (device, URL, video file)
    or a recording (.mcap), its calibration file, and its mount: camera (OpenCV axes) -> body rotation, row-major,
    and the optical centre in the body frame (default: at the origin looking along body +x)."""

    source: str
    calibration: str
    name: str = "cam0"
    mount_position_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    mount_rotation_body_camera: tuple[float, ...] = (0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0)
    pace: str = "realtime"   # realtime (a file at its own frame rate) | every_frame (offline replay: none dropped)
    record: bool = False     # publish every frame JPEG-compressed on vehicle/<i>/camera_jpeg (the run records it)
    stall_s: float = 0.5     # no frame for this long = "camera stalled"

    def __post_init__(self) -> None:
        if len(self.mount_rotation_body_camera) != 9:
            raise ValueError(f"mount_rotation_body_camera needs 9 values: got {len(self.mount_rotation_body_camera)}")
        if self.pace not in ("realtime", "every_frame"):
            raise ValueError(f"pace must be realtime or every_frame: got {self.pace!r}")
        if not self.stall_s > 0:
            raise ValueError(f"stall_s must be > 0: got {self.stall_s}")


@dataclass(frozen=True)
class AgentConfig:
    """One robot's configuration. Positions in ENU metres; desired_positions_m is the whole formation."""

    agent_id: int
    swarm: str
    count: int
    neighbours: tuple[int, ...]
    desired_positions_m: tuple[tuple[float, float, float], ...]
    range_neighbours: tuple[int, ...] = ()
    law: str = "bearing"                 # a built-in law (agent.laws.BUILTIN_LAWS) or "module.path:ClassName"
    law_params: tuple[tuple[str, object], ...] = ()  # [control.params]: the law's `params`, beside the built-in gains
    plugin_paths: tuple[str, ...] = ()   # folders a plug-in module may be imported from (the scenario file's own)
    estimators: tuple[str, ...] = ()     # [estimation] plugins: "module.path:ClassName", run in order before the law
    estimator_params: tuple[tuple[str, object], ...] = ()
    gain: float = 1.0
    distance_gain: float = 1.0
    rate_hz: float = 20.0
    max_speed_mps: float = 1.0
    dimension: int = 2
    lockstep: bool = True
    staleness_s: float = 1.0
    land_after_link_loss_s: float = 10.0  # link-loss failsafe: hold, then land after this long
    leader_velocity_mps: tuple[float, float, float] | None = None
    impairment: Impairment = field(default_factory=Impairment)
    link_impairments: dict[tuple[int, int], Impairment] = field(default_factory=dict)
    seed: int = 0
    status_hz: float = 2.0
    lockstep_wait_s: float = 5.0         # wall-time bound on waiting for a step's inputs (>= the world's deadline)
    session: SessionConfig = field(default_factory=SessionConfig)
    # (first, last) of every agent process of the run when processes hold several agents: the world serves
    # their vehicles, and they publish their shares, over batch/<first>-<last>/* (one message per process)
    batches: tuple[tuple[int, int], ...] = ()
    # a lockstep process of plain bearing-law agents steps them as arrays (agent.array_team); False: each agent's path
    array_ticks: bool = True
    vehicle_link: str = "sim"            # agent.links.VEHICLE_LINKS: sim | sim_batch | mavlink | ros
    sensing_link: str = "geometric"      # agent.links.SENSING_LINKS: geometric | geometric_batch | vision | camera
    cameras: tuple[CameraLinkSpec, ...] = ()  # sensing_link camera: the robot's own cameras
    marker_offset_body_m: tuple[float, float, float] = (0.0, 0.0, 0.0)  # camera link: where markers sit on bodies
    mavlink_url: str = ""                # e.g. udpin:127.0.0.1:14550 (we listen, the autopilot sends)
    autopilot: str = "ardupilot"         # ardupilot | px4
    # vehicle_link ros: the robot's namespace (<ns>/cmd_vel, <ns>/odom) and the ROS master; its base kind says how a
    # law's velocity becomes a Twist (omni: body frame; unicycle: (v, omega) by the look-ahead rule)
    ros_namespace: str = ""              # "" = /robot_<agent_id>
    ros_master_uri: str = ""             # http://127.0.0.1:11311/
    ground_kind: str = ""                # omni | unicycle ("" = not a ground base)
    ground_lookahead_m: float = 0.2      # unicycle: l of control.ground_drive.unicycle_twist
    ground_max_yaw_rate_rps: float = 2.0
    mavlink_signing_key: str = ""        # a mavlink-signing.key file (`zenflock keys`): sign the link; "": unsigned
    # world.vehicles = external: the swarm frame's origin (lat, lon deg, alt m AMSL) that HOME_POSITION places the
    # autopilot in; the agent takes off to takeoff_altitude_m (swarm z) before the run, reports its vehicle's state
    # on vehicle/<i>/reported for the world to measure from, and lands after it
    swarm_origin: tuple[float, float, float] | None = None
    takeoff_altitude_m: float = 0.0      # 0: the vehicle is flying already (the simulated endpoints)
    local_frame: bool = False            # external, estimation.frame = local: the autopilot's own frame, home as origin
    report_vehicle: bool = False
    sensing: str = "geometric"           # geometric (the world's vehicle/<i>/sense) | vision (own camera frames)
    sense_every_steps: int = 1           # vision: the camera exposes every this many control steps ...
    sense_phase: int = 0                 # ... at steps k with (k + sense_phase) % sense_every_steps == 0
    steer_yaw: bool = False              # vision with one forward camera: centre-steer the yaw on the neighbours
    marker_radius_m: float = 0.1         # vision: every robot's marker sphere
    marker_colours: tuple[tuple[float, float, float], ...] = ()  # vision: RGB in [0, 1] per agent id
    max_yaw_rate_rps: float = 1.0
    rotation: str = "vehicle"            # vehicle (bearings rotated with the vehicle's attitude) | consensus (eq. 13)
    rotation_gain: float = 0.5           # consensus: k of Tron eq. 7 on eq. 13
    rotation_reshaping_b: float = 2.0    # consensus: b of f_R, Tron eq. 15
    position: str = "none"               # none | bearing (Tron eq. 16-17) | bearing_distance (eq. 22)
    position_gain: float = 0.5           # bearing / bearing_distance: k of Tron eq. 7-8
    target: str = "none"                 # none | kcf | local_kf (agent.target_tracking)
    consensus_gain: float = 0.3          # kcf: eps of the consensus term
    consensus_normalised: bool = False   # kcf: gamma = eps / (1 + ||M_i||) (Olfati-Saber 2009) instead of eps
    target_noise_m: float = 3.1623       # [target] measurement_noise_m: R = sigma^2 I2
    target_process_noise: float = 10.0   # [target] process_noise: Q = q I2
    target_period_s: float = 0.05        # time between the target's measurement iterations (B = dt I)
    target_prior_m2: float = 10.0        # P(0) = this I2, x_bar(0) = 0
    target_marker_radius_m: float = 0.0  # vision: the target's sphere, found in the camera frames (0: not looked for)
    target_late_iterations: int = 10     # kcf: a neighbour's row this many iterations late is still fused
    safety: str = "none"                 # none | cbf (the zeroing-CBF safety filter on every velocity)
    safety_distance_m: float = 0.5       # D_c (flocking and safety cbf)
    cbf_gain: float = 1.0                # k_c
    follow: str = "none"                 # none | target (the formation follows this agent's target estimate)
    follow_gain: float = 1.0             # k of the follow term, 1/s

    def __post_init__(self) -> None:
        if not 0 <= self.agent_id < self.count:
            raise ValueError(f"agent_id must be in [0, {self.count}): got {self.agent_id}")
        if not self.law:
            raise ValueError("law must name a built-in law or module.path:ClassName: got ''")
        if self.sensing not in ("geometric", "vision"):
            raise ValueError(f"sensing must be geometric or vision: got {self.sensing!r}")
        if self.law == "ibvr" and self.sensing != "vision":
            raise ValueError("law ibvr needs sensing vision (it regulates apparent areas)")
        if self.sensing == "vision" and len(self.marker_colours) != self.count:
            raise ValueError(f"marker_colours has {len(self.marker_colours)} rows, expected {self.count}")
        if self.rotation not in ("vehicle", "consensus"):
            raise ValueError(f"rotation must be vehicle or consensus: got {self.rotation!r}")
        if self.target not in ("none", "kcf", "local_kf"):
            raise ValueError(f"target must be none, kcf or local_kf: got {self.target!r}")
        if self.safety not in ("none", "cbf"):
            raise ValueError(f"safety must be none or cbf: got {self.safety!r}")
        if self.follow not in ("none", "target") or (self.follow == "target" and self.target == "none"):
            raise ValueError(f"follow must be none, or target with a target filter: got {self.follow!r}")
        if self.position not in ("none", "bearing", "bearing_distance"):
            raise ValueError(f"position must be none, bearing or bearing_distance: got {self.position!r}")
        if self.sense_every_steps < 1:
            raise ValueError(f"sense_every_steps must be >= 1: got {self.sense_every_steps}")
        for name in ("gain", "rate_hz", "max_speed_mps", "staleness_s", "status_hz", "lockstep_wait_s",
                     "safety_distance_m", "cbf_gain", "follow_gain"):
            if getattr(self, name) <= 0:
                raise ValueError(f"{name} must be > 0: got {getattr(self, name)}")
        if self.batches and self.batch_of(self.agent_id) is None:
            raise ValueError(f"batches {self.batches} do not contain agent {self.agent_id}")
        if self.dimension not in (2, 3):
            raise ValueError(f"dimension must be 2 or 3: got {self.dimension}")
        if self.agent_id in self.neighbours:
            raise ValueError(f"agent {self.agent_id} lists itself as a neighbour")
        if len(self.desired_positions_m) != self.count:
            raise ValueError(f"desired_positions_m has {len(self.desired_positions_m)} rows, expected {self.count}")

    @property
    def period_s(self) -> float:
        return 1.0 / self.rate_hz

    def last_exposure_step(self, step: int) -> int:
        """The newest step <= `step` at which this agent's sensing produces a reading (-1: none yet)."""
        exposure = step - (step + self.sense_phase) % self.sense_every_steps
        return exposure if exposure >= 0 else -1

    def batch_of(self, agent: int) -> tuple[int, int] | None:
        """The batch (first, last) that holds `agent`, or None (no batching, or not covered)."""
        for first, last in self.batches:
            if first <= agent <= last:
                return first, last
        return None

    @property
    def is_leader(self) -> bool:
        return self.leader_velocity_mps is not None
