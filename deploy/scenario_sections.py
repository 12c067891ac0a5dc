"""The scenario file's sections (pydantic models), their bounds and field checks; deploy/scenario.py joins them."""

from __future__ import annotations

import math
import re
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

from agent.laws import BUILTIN_LAWS
from deploy.user_errors import one_line

PLUGIN_SPEC = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*:[A-Za-z_][A-Za-z0-9_]*$")


def _plugin_spec(value: str, what: str) -> str:
    if not PLUGIN_SPEC.match(value):
        raise ValueError(f"expected {what}module.path:ClassName: got {value!r}")
    return value


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message is one line naming the key path."""

    def __str__(self) -> str:  # one line even when a key, a value or a path holds a newline
        return one_line(super().__str__())


# Ranges of the scenario's numbers: every float is finite (NaN and +-inf are refused everywhere) and within
# these bounds, generous for a robot team and small enough that no derived figure overflows or waits forever.
MAX_DURATION_S = 86_400.0      # a run, a fault time or a fault's length: at most a day
MAX_SPEED_MPS = 100.0          # max_speed_mps and every leader velocity component
MAX_COORDINATE_M = 10_000.0    # initial points, formation points, spreads, scales, altitudes: within 10 km
MAX_GAIN = 1_000.0             # control gains
MAX_DELAY_MS = 60_000.0        # injected latency and jitter: at most a minute
MAX_SEED = 2**32 - 1           # seeds are 0 .. 2**32-1 (numpy's SeedSequence takes non-negative ints)
NAME_RE = r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$"  # one safe path component: runs/<name> never leaves runs/
SWARM_RE = r"^[A-Za-z0-9_-]{1,80}$"              # a Zenoh key chunk: zf/<swarm>/...
ROS_NAMESPACE_RE = r"^/[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$"  # a global ROS graph name: /nexus1
ROS_MASTER_RE = r"^(auto|http://[A-Za-z0-9.-]+:[0-9]{1,5}/?)$"

Coordinate = Annotated[float, Field(ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M)]
Speed = Annotated[float, Field(ge=-MAX_SPEED_MPS, le=MAX_SPEED_MPS)]
AgentId = Annotated[int, Field(ge=0, le=9_999)]


class _Section(BaseModel):
    # strict: `true` is not the number 1, nor 7.0 the count 7; finite: NaN and inf are refused everywhere
    model_config = ConfigDict(extra="forbid", frozen=True, allow_inf_nan=False, strict=True)


class AgentsSection(_Section):
    count: int = Field(7, ge=1, le=10_000)
    vehicle: Literal["point", "quadrotor", "omni", "unicycle"] = Field(
        "point", description="omni: a holonomic ground base | unicycle: a differential-drive base (2-D only)")
    initial: Union[Literal["random", "perturbed"], list[list[Coordinate]]] = Field(
        "random", description="random in a box of side initial_spread_m | perturbed: the formation with every "
                              "coordinate moved by up to +-initial_spread_m | [[x, y, z], ...] (m, within "
                              "+-10000)")
    initial_spread_m: float = Field(4.0, gt=0, le=MAX_COORDINATE_M, description="m, (0, 10000]")
    initial_yaw: Literal["auto", "zero", "face_neighbours", "random"] = Field(
        "auto", description="auto: face the graph neighbours with one forward camera, else 0 | random: seeded, "
                            "uniform in +-180 deg")
    static: list[AgentId] = Field([], description="agents that stay where they are (no law), e.g. IBVR's targets")
    altitude_m: float = Field(2.0, ge=-MAX_COORDINATE_M, le=MAX_COORDINATE_M,
                              description="quadrotor spawn height of the formation centre (ENU z)")
    per_process: int = Field(1, ge=1, le=1000, description="agents sharing one process and session")
    array_ticks: bool = Field(True, description="lockstep, per_process > 1, plain bearing law: a process steps its "
                                                "agents as arrays; false: each agent's own path (the reference)")
    link: Literal["zenoh", "mavlink", "ros"] = Field(
        "zenoh", description="ros: each agent drives its ground base through a ROS 1 master (cmd_vel, odom)")
    autopilot: Literal["ardupilot", "px4"] = "ardupilot"
    mavlink_port_base: int = Field(14550, ge=1024, le=65000)
    mavproxy: list[AgentId] = Field([], description="agents whose MAVLink link goes through a MAVProxy router")
    mavlink_urls: list[str] = Field([], description="world.vehicles = external: each agent's autopilot, a pymavlink "
                                                    "URL (tcp:127.0.0.1:5760, udpin:...); zenflock run --sitl sets them")
    ros_namespaces: list[Annotated[str, Field(pattern=ROS_NAMESPACE_RE)]] = Field(
        [], description="link = ros: each agent's robot namespace (<ns>/cmd_vel, <ns>/odom); default /robot_<i>")
    ground_max_speed_mps: float = Field(1.0, gt=0, le=MAX_SPEED_MPS, description="omni / unicycle: the base's "
                                                                                  "speed limit, m/s")
    ground_max_yaw_rate_rps: float = Field(2.0, gt=0, le=100, description="omni / unicycle: yaw-rate limit, rad/s")
    ground_lookahead_m: float = Field(0.2, gt=0, le=10, description="unicycle: l of the look-ahead point p + l h "
                                      "whose velocity the law sets (v = h^T u, omega = h_perp^T u / l)")
    autopilots: list[Literal["ardupilot", "px4"]] = Field(
        [], description="each agent's autopilot (a mixed swarm, e.g. --sitl with --px4); default: agents.autopilot "
                        "for every agent")
    mavlink_signing: bool = Field(False, description="MAVLink 2 signing on every agent's link: the swarm's key is "
                                                     "given to each autopilot (SETUP_SIGNING), then every packet is "
                                                     "signed and unsigned ones are refused; ArduPilot only")
    mavlink_signing_key: str | None = Field(None, description="agents.mavlink_signing: a `zenflock keys` "
                                                              "mavlink-signing.key file; default: the security.keys "
                                                              "folder's, else a new key in the run folder")

    def autopilot_of(self, agent: int) -> str:
        """Agent `agent`'s autopilot: agents.autopilots[agent], else agents.autopilot."""
        return self.autopilots[agent] if self.autopilots else self.autopilot

    @field_validator("initial")
    @classmethod
    def _points(cls, v):
        if isinstance(v, list):
            for k, p in enumerate(v):
                if len(p) not in (2, 3):
                    raise ValueError(f"point {k} has {len(p)} coordinates, expected 2 or 3")
        return v


class GraphSection(_Section):
    edges: Union[str, list[list[AgentId]]] = "knn:3"

    @field_validator("edges")
    @classmethod
    def _edges(cls, v):
        if isinstance(v, str):
            if v not in ("complete", "ring") and not (v.startswith("knn:") and v[4:].isdigit() and int(v[4:]) > 0):
                raise ValueError(f"expected complete, ring, knn:K or [[i, j], ...]: got {v!r}")
        else:
            _pairs(v)
        return v


def _pairs(edges: list[list[int]]) -> None:
    for e in edges:
        if len(e) != 2:
            raise ValueError(f"{e} must be a pair [i, j]")
        if e[0] == e[1]:
            raise ValueError(f"{e} joins agent {e[0]} to itself")


class FormationSection(_Section):
    shape: Literal["polygon", "line", "points"] = "polygon"
    scale_m: float = Field(2.0, gt=0, le=MAX_COORDINATE_M)
    points: list[list[Coordinate]] = []

    @field_validator("points")
    @classmethod
    def _points(cls, v):
        for k, p in enumerate(v):
            if len(p) not in (2, 3):
                raise ValueError(f"point {k} has {len(p)} coordinates, expected 2 or 3")
        return v


class CameraMountEntry(_Section):
    """Where one of a robot's own cameras sits (`zenflock agent --camera`, in --camera order): its optical centre
    in the body frame and its turn from the forward camera (control.camera_model.rotation_body_camera_from_rpy_deg)."""

    name: str = Field("", pattern=r"^[A-Za-z0-9._-]{0,64}$", description="default cam<k>")
    position_body_m: list[Annotated[float, Field(ge=-100, le=100)]] = Field([0.0, 0.0, 0.0], min_length=3,
                                                                            max_length=3)
    rpy_deg: list[Annotated[float, Field(ge=-360, le=360)]] = Field([0.0, 0.0, 0.0], min_length=3, max_length=3,
                                                                   description="roll, pitch (down +), yaw (left +)")


class SensingSection(_Section):
    mode: Literal["geometric", "vision"] = "geometric"
    bearing_noise_deg: float = Field(0.0, ge=0, le=90)
    range_noise_rel: float = Field(0.0, ge=0, le=1)
    range_edges: Union[Literal["all"], list[list[AgentId]]] = []
    proximity_radius_m: float = Field(3.0, ge=0, le=1000, description="geometric: every robot within this range is "
                                      "sensed (bearing + range, the noise above), graph neighbour or not, for safety "
                                      "(control.safety = cbf, law flocking); 0: none")
    camera_hz: float = Field(10.0, gt=0, le=1000, description="vision: exposures per second per vehicle")
    fov_deg: float = Field(100.0, gt=0, lt=170, description="vision: horizontal field of view of each camera")
    width: int = Field(320, ge=16, le=4096)
    height: int = Field(240, ge=16, le=4096)
    cameras: int = Field(1, ge=1, le=8, description="1 forward (with centre steering) or several around the body")
    marker_radius_m: float = Field(0.15, gt=0, le=2)
    sky: bool = Field(True, description="vision: the world's cameras draw the sky; false: a black background "
                      "(about half of llvmpipe's time a frame; the markers' pixels the same)")
    camera_mounts: list[CameraMountEntry] = Field([], max_length=8, description="a robot's own cameras "
                                                  "(zenflock agent --camera): the mount of each, in flag order")

    @field_validator("range_edges")
    @classmethod
    def _range_edges(cls, v):
        if isinstance(v, list):
            _pairs(v)
        return v


class ControlSection(_Section):
    law: str = Field("bearing", description="bearing | bearing_distance | ibvr | flocking | module.path:ClassName "
                                            "(a plug-in law, importable from the scenario's folder or PYTHONPATH)")
    params: dict[str, Any] = Field({}, description="the law's `params` (agent.algorithm.Law)")
    gain: float = Field(1.0, gt=0, le=MAX_GAIN, description="(0, 1000]")
    distance_gain: float = Field(1.0, gt=0, le=MAX_GAIN, description="(0, 1000]")
    rate_hz: float = Field(20.0, ge=0.1, le=1000)
    max_speed_mps: float = Field(1.0, gt=0, le=MAX_SPEED_MPS, description="m/s, (0, 100]")
    converge_bearing_deg: float = Field(1.0, gt=0, le=180)
    converge_distance_rel: float = Field(0.05, gt=0, le=10, description="ibvr: converged = every edge's relative "
                                                                        "distance error below this for 2 s")
    staleness_s: float = Field(1.0, gt=0, le=MAX_DURATION_S)
    safety: Literal["none", "cbf"] = Field(
        "none", description="cbf: every velocity the law (or follow) gives passes the zeroing-CBF safety filter "
                            "p_ij^T v <= cbf_gain (|p_ij|^2 - safety_distance_m^2) on every robot within "
                            "sensing.proximity_radius_m")
    safety_distance_m: float = Field(0.5, gt=0, le=100, description="D_c of the barrier (law flocking and safety cbf)")
    cbf_gain: float = Field(1.0, gt=0, le=MAX_GAIN, description="k_c of the barrier, 1/(m s)")
    follow: Literal["none", "target"] = Field(
        "none", description="target: the formation, centred, follows the agent's own [estimation] target estimate")
    follow_gain: float = Field(1.0, gt=0, le=MAX_GAIN, description="follow: k of v += k (x_target + o_i - p_i), 1/s")

    @field_validator("law")
    @classmethod
    def _law(cls, v):
        return v if v in BUILTIN_LAWS else _plugin_spec(v, f"one of {', '.join(BUILTIN_LAWS)} or ")

    @field_validator("params")
    @classmethod
    def _params(cls, v):
        return _finite_values(v)


def _finite_values(params: dict) -> dict:
    """A plug-in's params hold no NaN or infinity either (nested tables and arrays included)."""
    def walk(value, path: str) -> None:
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{path} must be a finite number: got {value}")
        if isinstance(value, dict):
            for k, x in value.items():
                walk(x, f"{path}.{k}")
        elif isinstance(value, list):
            for k, x in enumerate(value):
                walk(x, f"{path}[{k}]")
    for key, value in params.items():
        walk(value, str(key))
    return params


class EstimationSection(_Section):
    plugins: list[str] = Field([], description="estimators run in order before the law: module.path:ClassName")
    params: dict[str, Any] = Field({}, description="the estimators' `params` (agent.algorithm.Estimator)")
    frame: Literal["shared", "local"] = Field(
        "shared", description="local: the world reports each vehicle in its own odometry frame (seeded yaw in "
                              "+-180 deg, origin up to local_offset_m away; roll and pitch true); with "
                              "world.vehicles = external, each autopilot's own frame (north-aligned, its home the "
                              "origin)")
    local_offset_m: float = Field(5.0, ge=0, le=1000, description="local: largest odometry origin offset")
    rotation: Literal["vehicle", "consensus"] = Field(
        "vehicle", description="consensus: bearings rotated with a rotation estimated by Tron eq. 13/15 from "
                               "relative yaws of mutual bearings (Fig. 6); vehicle: with the vehicle's attitude")
    rotation_gain: float = Field(0.5, gt=0, le=100, description="consensus: gain k of eq. 7 on eq. 13 (1/s)")
    rotation_reshaping_b: float = Field(2.0, gt=0, le=100, description="consensus: b of f_R, eq. 15")
    position: Literal["none", "bearing", "bearing_distance"] = Field(
        "none", description="each agent's position in the common frame: bearing (Tron eq. 16-17, lambda >= 1) | "
                            "bearing_distance (eq. 22 on sensing.range_edges)")
    position_gain: float = Field(0.5, gt=0, le=100, description="bearing / bearing_distance: gain k of eq. 7-8")
    target: Literal["none", "kcf", "local_kf"] = Field(
        "none", description="the [target]'s position per agent: kcf (Kalman consensus filter on own and neighbours' "
                            "shared measurements, poster; Olfati-Saber 2007) | local_kf (own measurements only)")
    consensus_gain: float = Field(0.3, ge=0, le=100, description="kcf: eps of the consensus term")
    consensus_normalised: bool = Field(
        False, description="kcf: the consensus term's gain gamma = eps / (1 + ||M_i||) (Olfati-Saber 2009), which "
                           "keeps a node short of measurements stable; false: gamma = eps, the poster's")
    target_prior_m2: float = Field(10.0, gt=0, le=1e6, description="kcf / local_kf: P(0) = this I2 at x_bar(0) = 0")
    target_late_iterations: int = Field(
        10, ge=0, le=1000, description="kcf: a neighbour's information for an iteration fused up to this many "
                                       "iterations ago is fused into it and the filter re-run to the newest "
                                       "(control.kcf_delayed); older is counted too old; 0: late information dropped")

    @field_validator("plugins")
    @classmethod
    def _plugins(cls, v):
        return [_plugin_spec(p, "") for p in v]

    @field_validator("params")
    @classmethod
    def _params(cls, v):
        return _finite_values(v)


class TargetSection(_Section):
    """A moving planar target every robot within sensing_range_m measures (sim.target)."""

    path: Literal["circle", "line", "random_walk"] = Field(
        "random_walk", description="random_walk: x(k+1) = x(k) + w, w ~ N(0, process_noise dt I2), dt = 1 / "
                                   "rate_hz | circle of radius_m | line along x, at speed_mps from center_m")
    center_m: list[float] = Field([0.0, 0.0], min_length=2, max_length=2)
    radius_m: float = Field(5.0, gt=0, le=1e4)
    speed_mps: float = Field(0.5, ge=0, le=100)
    sensing_range_m: float = Field(1000.0, gt=0, le=1e6)
    measurement_noise_m: float = Field(3.1623, gt=0, le=1e3, description="sigma per axis (R = sigma^2 I2): each "
                                       "robot measures the target relative to itself, a body-frame bearing and range "
                                       "to the target moved by N(0, sigma^2 I2); vision: the filter's R only (the "
                                       "cameras' errors are their own)")
    process_noise: float = Field(10.0, ge=0, le=1e6, description="q of Q = q I2, m^2/s (q dt I2 per iteration)")
    rate_hz: float = Field(20.0, gt=0, le=1000, description="measurements per second, at most control.rate_hz; "
                           "vision: not used (the target is found in each robot's exposure of sensing.camera_hz)")
    marker_radius_m: float = Field(0.25, gt=0, le=10, description="vision: the black sphere the cameras see")


class _Impairment(_Section):
    """What a link does to shares (transport.faults.Impairment, in scenario units)."""

    loss: float = Field(0.0, ge=0, le=1)
    burst_loss: float = Field(0.0, ge=0, lt=1)
    burst_length: float = Field(1.0, ge=1, le=1e6)
    latency_ms: float = Field(0.0, ge=0, le=MAX_DELAY_MS, description="[0, 60000]")
    jitter_ms: float = Field(0.0, ge=0, le=MAX_DELAY_MS, description="[0, 60000]")
    duplicate: float = Field(0.0, ge=0, le=1)


class LinkSection(_Impairment):
    src: AgentId
    dst: AgentId


class NetworkSection(_Impairment):
    links: list[LinkSection] = []


class LeaderSection(_Section):
    agent: AgentId = 0
    velocity_mps: list[Speed] = Field([0.0, 0.0, 0.0], description="each component within +-100 m/s")

    @field_validator("velocity_mps")
    @classmethod
    def _v(cls, v):
        if len(v) not in (2, 3):
            raise ValueError(f"expected [vx, vy] or [vx, vy, vz]: got {len(v)} values")
        return v


class FaultEntry(_Section):
    """kill (SIGKILL) | freeze (SIGSTOP for for_s, then SIGCONT) | restart (a killed agent comes back
    with fresh state): on the agent's process with agents.per_process = 1, on that one agent of its process
    (ops/fault, agent.agent_faults) with more | partition (groups cut from each other for for_s) | hide (vision: agent's marker
    vanishes from every camera for for_s) | link_down (`zenflock run --hosts --netns`: host `host`'s network
    interface down for for_s, then up again)."""

    at_s: float = Field(ge=0, le=MAX_DURATION_S, description="s of sim time, [0, 86400]")
    kind: Literal["kill", "freeze", "restart", "partition", "hide", "link_down"]
    agent: AgentId = 0
    for_s: float = Field(5.0, gt=0, le=MAX_DURATION_S)
    groups: list[list[AgentId]] = []
    host: str | None = Field(None, description="link_down: the host (a name of --hosts) whose link goes down")

    @model_validator(mode="after")
    def _groups(self):
        if self.kind == "partition" and len(self.groups) < 2:
            raise ValueError("a partition needs groups = [[...], [...]] (two or more)")
        if self.kind == "link_down" and not self.host:
            raise ValueError("a link_down needs host = \"<name>\" (a host of --hosts)")
        return self


class WorldSection(_Section):
    physics_hz: float = Field(500.0, ge=200, le=10_000)
    # wall time the world waits for each live agent's command of a step (agents wait as long for their inputs); a
    # dead agent leaves at once (liveliness) and a frozen one within its 2 s lease, so a long deadline costs nothing
    # until a live process really is that late: then the run is counted as not reproducible
    lockstep_deadline_s: float = Field(5.0, gt=0, le=3600)
    record: bool = True
    record_cameras: bool = Field(False, description="vision: also log every camera frame (large)")
    vehicles: Literal["simulated", "external"] = Field(
        "simulated", description="external: the world simulates no vehicle; it takes each agent's autopilot "
                                 "telemetry (SITL, or real drones) and measures from it as a motion-capture system")
    origin: list[float] = Field(
        [-35.363262, 149.165237, 584.0], min_length=3, max_length=3,
        description="external: the swarm frame's origin [lat deg, lon deg, alt m AMSL]; each autopilot's "
                    "HOME_POSITION places its local frame in that one")
    serve: Literal["zenoh", "ros"] = Field(
        "zenoh", description="ros: every simulated ground robot is served as a ROS robot (<ns>/cmd_vel in, <ns>/odom "
                             "out, camera frames on <ns>/usb_cam/image_raw in vision mode) through [ros] master")
    track_closest_pair: bool | None = Field(
        None, description="the truth carries the least vehicle distance over every physics step (summary "
                          "min_pairwise_distance_physics_m); default: on with control.law = flocking or safety = cbf")

    @field_validator("origin")
    @classmethod
    def _geodetic(cls, v):
        if not (-89.0 <= v[0] <= 89.0 and -180.0 <= v[1] <= 180.0 and -500.0 <= v[2] <= 9000.0):
            raise ValueError(f"must be [lat deg in -89..89, lon deg in -180..180, alt m in -500..9000]: got {v}")
        return v


class RosSection(_Section):
    master: str = Field("auto", pattern=ROS_MASTER_RE, description="auto: zenflock run starts rosmaster on a free "
                        "127.0.0.1 port for the run and stops it | http://HOST:PORT/: an existing master")


class SecuritySection(_Section):
    enabled: bool = Field(False, description="mutual TLS for every process and the router's default-deny access "
                                             "control (transport.security); zenflock run --secure sets it")
    keys: str | None = Field(None, description="a `zenflock keys` folder; default: new keys in the run folder")
