"""A scenario turned into what each process runs: the world's config and every agent's config."""

from __future__ import annotations

import math
import os
from dataclasses import dataclass, replace

import numpy as np

from agent.config import AgentConfig, CameraLinkSpec
from control.formation_shapes import formation_points
from control.ground_drive import GroundLimits
from control.graphs import edges_from_spec, neighbour_lists
from deploy.scenario import Scenario, ScenarioError
from sim.target import TargetSpec
from sim.world_config import WorldConfig, marker_colour
from transport.faults import Impairment
from transport.session import SessionConfig

MIN_START_SEPARATION_M = 0.6


@dataclass(frozen=True)
class RunPlan:
    scenario: Scenario
    swarm: str
    desired_m: np.ndarray                  # (N,3)
    initial_m: np.ndarray                  # (N,3)
    edges: list[tuple[int, int]]
    range_pairs: frozenset[tuple[int, int]]
    world: WorldConfig
    agents: tuple[AgentConfig, ...]


def random_start(count: int, dimension: int, spread_m: float, rng: np.random.Generator) -> np.ndarray:
    """Uniform in a cube (square in 2-D) of side spread_m, at least MIN_START_SEPARATION_M apart when it fits."""
    positions = np.zeros((count, 3))
    separation = min(MIN_START_SEPARATION_M, 0.5 * spread_m / max(1.0, count ** (1.0 / dimension)))
    for i in range(count):
        for _ in range(1000):
            p = np.zeros(3)
            p[:dimension] = rng.uniform(-spread_m / 2, spread_m / 2, dimension)
            if i == 0 or np.min(np.linalg.norm(positions[:i] - p, axis=1)) >= separation:
                break
        positions[i] = p
    return positions


def vertical_fov_deg(horizontal_fov_deg: float, width_px: int, height_px: int) -> float:
    """A pinhole camera's vertical field of view for a horizontal one: tan(v/2) = tan(h/2) H / W."""
    half = math.atan(math.tan(math.radians(horizontal_fov_deg) / 2.0) * height_px / width_px)
    return math.degrees(2.0 * half)


def facing_yaw(positions_m: np.ndarray, i: int, neighbours: list[int]) -> float:
    """Yaw (rad) pointing agent i's forward camera at the mean direction to its neighbours (0 with none)."""
    if not neighbours:
        return 0.0
    delta = positions_m[list(neighbours), :2] - positions_m[i, :2]
    norms = np.linalg.norm(delta, axis=1, keepdims=True)
    centre = (delta / np.maximum(norms, 1e-9)).mean(axis=0)
    return float(math.atan2(centre[1], centre[0])) if np.linalg.norm(centre) > 1e-9 else 0.0


def name_as_swarm(name: str) -> str:
    """A scenario name as a Zenoh key chunk: characters other than letters, digits, '-' and '_' become '-'."""
    return "".join(c if c.isascii() and (c.isalnum() or c in "-_") else "-" for c in name)


def run_swarm(scenario: Scenario) -> str:
    """The swarm id of one run: the scenario's `swarm` if it pins one, else its name and 6 random hex digits, so
    two runs on one router never mix. Only key expressions use it: no random stream of the run is seeded by it."""
    import secrets
    return scenario.swarm or f"{name_as_swarm(scenario.name)}-{secrets.token_hex(3)}"


def agent_spans(count: int, per_process: int) -> list[tuple[int, int]]:
    """The agents of each agent process as (first, last): consecutive ids, `per_process` to a process."""
    return [(k, min(k + per_process, count) - 1) for k in range(0, count, per_process)]


def _impairment(section) -> Impairment:
    return Impairment(loss=section.loss, burst_loss=section.burst_loss, burst_length=section.burst_length,
                      latency_s=section.latency_ms / 1e3, jitter_s=section.jitter_ms / 1e3,
                      duplicate=section.duplicate)


def barrier_reach_m(max_speed_mps: float, cbf_gain: float, safety_distance_m: float) -> float:
    """The distance at which a robot at max speed first meets the zeroing-CBF row p^T v <= k_c (|p|^2 - D_c^2) of a
    robot ahead: the root of v |p| = k_c (|p|^2 - D_c^2), (v + sqrt(v^2 + 4 k_c^2 D_c^2)) / (2 k_c)."""
    v, k, d = max_speed_mps, cbf_gain, safety_distance_m
    return (v + math.sqrt(v * v + 4.0 * k * k * d * d)) / (2.0 * k)


def _check_safety_sensing(s: Scenario, every_edge_ranged: bool) -> None:
    """What control.safety = cbf and the flocking law need sensed: the flocking sum a range to every graph neighbour;
    the barrier proximity sensing (geometric) out beyond where it acts, or (by camera) every robot a neighbour."""
    flocking, cbf = s.control.law == "flocking", s.control.safety == "cbf"
    if not (flocking or cbf):
        return
    what = "control.law = flocking" if flocking else "control.safety = cbf"
    if flocking and not every_edge_ranged:
        raise ScenarioError(f"{what} needs a range to every graph neighbour (its sync sum): "
                            "set sensing.range_edges = \"all\"")
    if s.sensing.mode == "vision":  # no proximity list: the barrier has the graph's measurements only
        if not (s.graph.edges == "complete" and every_edge_ranged):
            raise ScenarioError(f"{what} with sensing.mode = vision keeps clear of graph neighbours only: "
                                "set graph.edges = \"complete\" and sensing.range_edges = \"all\"")
        return
    c = s.control
    reach = barrier_reach_m(c.max_speed_mps, c.cbf_gain, c.safety_distance_m)
    if s.sensing.proximity_radius_m < reach:
        raise ScenarioError(f"{what} needs sensing.proximity_radius_m >= {reach:.2f} m (where its barrier acts at "
                            f"control.max_speed_mps): got {s.sensing.proximity_radius_m:g}")


def _proximity_read(s: Scenario) -> bool:
    """Whether anything reads the proximity list (the barrier, or a plug-in law or estimator that may): only then does
    the world measure it and put it in every sense (1000 robots: tens of ms a step)."""
    plugin = ":" in s.control.law or bool(s.estimation.plugins)
    return s.sensing.mode == "geometric" and (s.control.safety == "cbf" or s.control.law == "flocking" or plugin)


def make_plan(scenario: Scenario, session: SessionConfig, *, swarm: str | None = None) -> RunPlan:
    """Everything derived from a scenario; raises ScenarioError naming the key on inconsistencies."""
    s = scenario
    n, d = s.agents.count, s.dimension
    rng = np.random.default_rng([s.seed, 0x1A17])
    try:
        desired = formation_points(s.formation.shape, n, d, s.formation.scale_m,
                                   s.formation.points if s.formation.shape == "points" else None)
    except ValueError as exc:
        raise ScenarioError(f"formation: {exc}") from None
    try:
        edges = edges_from_spec(s.graph.edges, desired)
    except ValueError as exc:
        raise ScenarioError(f"graph.edges: {exc}") from None
    edge_set = set(edges)
    if s.sensing.range_edges == "all":
        range_pairs = frozenset(edges)
    else:
        pairs = []
        for e in s.sensing.range_edges:
            pair = (min(e), max(e))
            if pair not in edge_set:
                raise ScenarioError(f"sensing.range_edges: {list(e)} is not an edge of the graph")
            pairs.append(pair)
        range_pairs = frozenset(pairs)
    _check_safety_sensing(s, range_pairs == edge_set)
    if s.control.law == "bearing_distance" and not range_pairs:
        raise ScenarioError("control.law: bearing_distance needs sensing.range_edges")
    if isinstance(s.agents.initial, list):
        initial = np.zeros((n, 3))
        for i, p in enumerate(s.agents.initial):
            initial[i, :len(p)] = p
    elif s.agents.initial == "perturbed":
        initial = desired.copy()
        initial[:, :d] += rng.uniform(-s.agents.initial_spread_m, s.agents.initial_spread_m, (n, d))
    else:
        initial = random_start(n, d, s.agents.initial_spread_m, rng)
    if s.agents.vehicle == "quadrotor":
        initial[:, 2] += s.agents.altitude_m
        if np.any(initial[:, 2] < 0.3):
            raise ScenarioError("agents.altitude_m: quadrotors would start below 0.3 m; raise it")
    ground = s.agents.vehicle in ("omni", "unicycle")
    if ground or (d == 2 and s.agents.vehicle == "point" and isinstance(s.agents.initial, list)):
        initial[:, 2] = 0.0  # a ground base stands on the floor
    neighbours = neighbour_lists(edges, n)
    vision = s.sensing.mode == "vision"
    camera_every = max(1, int(round(s.control.rate_hz / s.sensing.camera_hz)))
    face = s.agents.initial_yaw == "face_neighbours" or (
        s.agents.initial_yaw == "auto" and vision and s.sensing.cameras == 1)
    yaws = tuple(facing_yaw(initial, i, neighbours[i]) if face else 0.0 for i in range(n))
    if s.agents.initial_yaw == "random":  # its own stream: the other seeded draws of a run stay what they were
        yaws = tuple(np.random.default_rng([s.seed, 0x7A3]).uniform(-math.pi, math.pi, n).tolist())
    ros = s.agents.link == "ros"
    namespaces = tuple(s.agents.ros_namespaces) or tuple(f"/robot_{i}" for i in range(n))
    master = s.ros.master if s.ros.master != "auto" else os.environ.get("ROS_MASTER_URI", "")
    swarm = swarm or s.swarm or name_as_swarm(s.name)
    lockstep = s.mode == "lockstep"
    default_imp = _impairment(s.network)
    links = {(link.src, link.dst): _impairment(link) for link in s.network.links}
    mav = s.agents
    external = s.world.vehicles == "external"
    agent_urls = tuple(f"udpin:127.0.0.1:{mav.mavlink_port_base + i}" for i in range(n)) if mav.link == "mavlink" else ()
    world_urls = tuple(f"udpout:127.0.0.1:{mav.mavlink_port_base + (100 if i in mav.mavproxy else 0) + i}"
                       for i in range(n)) if mav.link == "mavlink" else ()
    if external:  # the agents' own autopilots (SITL or real drones; zenflock run refuses none); the world simulates none
        agent_urls, world_urls = tuple(mav.mavlink_urls) or ("",) * n, ()
    # a process of several agents takes its vehicles' states and senses in one message per step and sends their
    # setpoints in one: the world then makes one put per process instead of two per vehicle
    spans = agent_spans(n, s.agents.per_process) if s.agents.per_process > 1 else []
    world = WorldConfig(
        swarm=swarm, vehicle=s.agents.vehicle, initial_positions_m=tuple(map(tuple, initial.tolist())),
        neighbours=tuple(tuple(nb) for nb in neighbours), range_pairs=range_pairs,
        proximity_radius_m=s.sensing.proximity_radius_m if _proximity_read(s) else 0.0,
        control_period_s=1.0 / s.control.rate_hz, physics_hz=s.world.physics_hz, duration_s=s.duration_s,
        lockstep=lockstep, bearing_noise_rad=math.radians(s.sensing.bearing_noise_deg),
        range_noise_rel=s.sensing.range_noise_rel, seed=s.seed,
        lockstep_deadline_s=s.world.lockstep_deadline_s, session=session, mavlink_endpoints=world_urls,
        autopilot=mav.autopilot, marker_radius_m=s.sensing.marker_radius_m, sensing=s.sensing.mode,
        camera_every_steps=camera_every, cameras=s.sensing.cameras,
        camera_fovy_deg=vertical_fov_deg(s.sensing.fov_deg, s.sensing.width, s.sensing.height),
        camera_width_px=s.sensing.width, camera_height_px=s.sensing.height, camera_sky=s.sensing.sky,
        initial_yaws_rad=yaws,
        vehicle_batches=tuple(spans), frame="shared" if external else s.estimation.frame,
        local_offset_m=s.estimation.local_offset_m, dimension=d, target=_target_spec(s), ground_limits=_ground_limits(s),
        ros_namespaces=namespaces if s.world.serve == "ros" else (), ros_master_uri=master,
        vehicles=s.world.vehicles, track_closest_pair=(s.world.track_closest_pair if s.world.track_closest_pair is not None
                            else s.control.safety == "cbf" or s.control.law == "flocking"))
    desired_t = tuple(map(tuple, desired.tolist()))
    plugin_paths = (str(s.folder),) if s.folder is not None else ()
    vehicle_link = mav.link if mav.link in ("mavlink", "ros") else "sim_batch" if spans else "sim"
    sensing_link = "vision" if vision else "geometric_batch" if spans else "geometric"
    ros_camera = {}
    if vision and s.world.serve == "ros":  # each robot sees through its ROS camera, as usb_cam publishes it
        sensing_link, ros_camera = "camera", _ros_camera(s)
    agents = []
    for i in range(n):
        leader_v = None
        if s.leader is not None and s.leader.agent == i:
            v = list(s.leader.velocity_mps) + [0.0] * (3 - len(s.leader.velocity_mps))
            leader_v = tuple(float(x) for x in v)
        if i in s.agents.static:
            leader_v = (0.0, 0.0, 0.0)
        agents.append(AgentConfig(
            agent_id=i, swarm=swarm, count=n, neighbours=tuple(neighbours[i]), desired_positions_m=desired_t,
            range_neighbours=tuple(j for j in neighbours[i] if (min(i, j), max(i, j)) in range_pairs),
            law=s.control.law, law_params=tuple(s.control.params.items()), plugin_paths=plugin_paths,
            estimators=tuple(s.estimation.plugins), estimator_params=tuple(s.estimation.params.items()),
            gain=s.control.gain, distance_gain=s.control.distance_gain,
            rate_hz=s.control.rate_hz, max_speed_mps=s.control.max_speed_mps, dimension=d, lockstep=lockstep,
            staleness_s=s.control.staleness_s, leader_velocity_mps=leader_v, impairment=default_imp,
            link_impairments=links, seed=s.seed, lockstep_wait_s=s.world.lockstep_deadline_s,
            session=session, vehicle_link=vehicle_link, sensing_link=sensing_link, batches=tuple(spans),
            array_ticks=s.agents.array_ticks,
            mavlink_url=agent_urls[i] if agent_urls else "", autopilot=mav.autopilot_of(i), sensing=s.sensing.mode,
            mavlink_signing_key=(mav.mavlink_signing_key or "") if mav.mavlink_signing else "",
            sense_every_steps=camera_every if vision else 1, sense_phase=i % camera_every if vision else 0,
            steer_yaw=vision and s.sensing.cameras == 1, marker_radius_m=s.sensing.marker_radius_m,
            marker_colours=tuple(marker_colour(j, n)[:3] for j in range(n)) if vision else (),
            rotation=s.estimation.rotation, rotation_gain=s.estimation.rotation_gain,
            rotation_reshaping_b=s.estimation.rotation_reshaping_b, position=s.estimation.position,
            position_gain=s.estimation.position_gain, safety=s.control.safety,
            safety_distance_m=s.control.safety_distance_m, cbf_gain=s.control.cbf_gain, follow=s.control.follow,
            follow_gain=s.control.follow_gain, swarm_origin=tuple(s.world.origin) if external else None,
            takeoff_altitude_m=float(initial[i, 2]) if external else 0.0, report_vehicle=external,
            local_frame=external and s.estimation.frame == "local",
            ros_namespace=namespaces[i] if ros else "", ros_master_uri=master if ros else "",
            ground_kind=s.agents.vehicle if ground else "", ground_lookahead_m=s.agents.ground_lookahead_m,
            ground_max_yaw_rate_rps=s.agents.ground_max_yaw_rate_rps,
            **({"cameras": (replace(ros_camera["camera"], source=f"ros:{namespaces[i]}/{ROS_CAMERA_TOPIC}"),),
                "marker_offset_body_m": ros_camera["marker_offset_body_m"]} if ros_camera else {}),
            **_target_filter(s)))
    return RunPlan(s, swarm, desired, initial, edges, range_pairs, world, tuple(agents))


ROS_CAMERA_TOPIC = "usb_cam/image_raw"  # sim.ros_robots.CAMERA_TOPIC: where the world's ROS robots show their camera


def _ros_camera(s) -> dict:
    """vision with world.serve = ros: the camera link's camera (its calibration the topic's camera_info) where the
    world's forward camera sits on a point body, and where the markers sit (sim.vehicles)."""
    from sim.vehicles import PointParams, camera_position_body_m
    body = PointParams()
    camera = CameraLinkSpec(source="", calibration="", name="cam0",
                            mount_position_body_m=camera_position_body_m(0.0, body.body_half_size_m,
                                                                         body.camera_forward_m))
    return {"camera": camera, "marker_offset_body_m": (0.0, 0.0, body.body_half_size_m[2] + s.sensing.marker_radius_m)}


def _ground_limits(s) -> GroundLimits:
    a = s.agents
    return GroundLimits(max_speed_mps=a.ground_max_speed_mps, max_yaw_rate_rps=a.ground_max_yaw_rate_rps,
                        lookahead_m=a.ground_lookahead_m)


def _target_every_steps(s) -> int:
    """Control steps between the target's measurement iterations: [target] rate_hz's; in vision mode the camera
    period's (every robot finds the target in its one exposure of each period)."""
    hz = s.sensing.camera_hz if s.sensing.mode == "vision" else s.target.rate_hz
    return max(1, int(round(s.control.rate_hz / hz)))


def _target_spec(s) -> TargetSpec | None:
    t = s.target
    if t is None:
        return None
    return TargetSpec(path=t.path, center_m=tuple(t.center_m), radius_m=t.radius_m, speed_mps=t.speed_mps,
                      sensing_range_m=t.sensing_range_m, measurement_noise_m=t.measurement_noise_m,
                      process_noise=t.process_noise, every_steps=_target_every_steps(s),
                      marker_radius_m=t.marker_radius_m)


def _target_filter(s) -> dict:
    """The AgentConfig fields of [estimation] target: the filter's model is the [target]'s own (R, Q, dt)."""
    if s.target is None or s.estimation.target == "none":
        return {}
    return {"target": s.estimation.target, "consensus_gain": s.estimation.consensus_gain,
            "consensus_normalised": s.estimation.consensus_normalised,
            "target_noise_m": s.target.measurement_noise_m, "target_process_noise": s.target.process_noise,
            "target_period_s": _target_every_steps(s) / s.control.rate_hz,
            "target_prior_m2": s.estimation.target_prior_m2,
            "target_late_iterations": s.estimation.target_late_iterations,
            "target_marker_radius_m": s.target.marker_radius_m if s.sensing.mode == "vision" else 0.0}


def check_plugins(plan: RunPlan) -> None:
    """Every agent's law and estimators can be found, imported and made with their parameters (else a one-line
    ScenarioError naming the key): a run with a bad plug-in is refused before any process starts."""
    from agent.plugins import PluginError, make_estimators, make_law
    for config in plan.agents:
        try:
            make_law(config)
            make_estimators(config)
        except PluginError as exc:
            raise ScenarioError(str(exc)) from None
