"""`zenflock agent --camera SOURCE --calibration FILE [--mount ...]`: the flags turned into the camera link's
AgentConfig (agent.links.camera), every problem one line naming the flag."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from agent.config import AgentConfig, CameraLinkSpec
from agent.links.camera_calibration import CalibrationError, load_calibration
from control.camera_model import rotation_body_camera_from_rpy_deg
from deploy.user_errors import UsageError

PACES = ("realtime", "every_frame")


def parse_mount(text: str) -> tuple[tuple[float, float, float], tuple[float, ...]]:
    """'x,y,z[,roll,pitch,yaw]' (m, deg) -> (position_body_m, row-major R_body_camera)."""
    try:
        values = [float(v) for v in text.split(",")]
    except ValueError:
        values = []
    if len(values) not in (3, 6) or not all(abs(v) <= 360.0 for v in values):
        raise UsageError(f"--mount expects x,y,z[,roll,pitch,yaw] in m and deg (pitch down +, yaw left +): "
                         f"got {text!r}")
    x, y, z, *rpy = values + ([0.0, 0.0, 0.0] if len(values) == 3 else [])
    rotation = rotation_body_camera_from_rpy_deg(*rpy)
    return (x, y, z), tuple(float(v) for v in rotation.ravel())


def _check_source(source: str) -> None:
    """A file must be there; a device index, a URL (rtsp://...) or a GStreamer pipeline ('!') is OpenCV's to open."""
    if source.startswith("ros:"):  # a ROS image topic: agent/links/ros_camera.py
        if not source.startswith("ros:/") or source.endswith("/"):
            raise UsageError(f"--camera {source}: a ROS camera is ros:/TOPIC, e.g. ros:/nexus1/usb_cam/image_raw")
        return
    if source.isdigit() or "://" in source or "!" in source or source.startswith("/dev/"):
        return
    if not Path(source).is_file():
        raise UsageError(f"--camera {source}: no such file (a video, a .mcap recording, a device or a URL)")


def camera_specs(sources: list[str], calibrations: list[str], mounts: list[str], scenario, *, record: bool,
                 pace: str) -> tuple[CameraLinkSpec, ...]:
    """One CameraLinkSpec per --camera; --calibration once for all or once per camera; a --mount per camera, else
    the scenario's sensing.camera_mounts in order, else forward at the body origin."""
    if pace not in PACES:
        raise UsageError(f"--camera-pace must be realtime or every_frame: got {pace!r}")
    if not calibrations and all(source.startswith("ros:") for source in sources):
        calibrations = [""]  # every camera a ROS topic: each one's camera_info is its calibration
    if len(calibrations) not in (1, len(sources)):
        raise UsageError(f"--calibration: give one for all cameras or one per --camera ({len(sources)}): got "
                         f"{len(calibrations)}")
    if mounts and len(mounts) != len(sources):
        raise UsageError(f"--mount: give one per --camera ({len(sources)}): got {len(mounts)}")
    entries = list(scenario.sensing.camera_mounts)
    specs = []
    for k, source in enumerate(sources):
        _check_source(source)
        calibration = calibrations[k if len(calibrations) > 1 else 0]
        try:
            if calibration or not source.startswith("ros:"):  # a ROS camera without a file: its camera_info
                load_calibration(calibration)  # refused here in one line, not in the agent's link after start-up
        except CalibrationError as exc:
            raise UsageError(f"--calibration {exc}") from None
        name = f"cam{k}"
        if mounts:
            position, rotation = parse_mount(mounts[k])
        elif k < len(entries):
            entry = entries[k]
            name = entry.name or name
            position = tuple(entry.position_body_m)
            rotation = tuple(float(v) for v in rotation_body_camera_from_rpy_deg(*entry.rpy_deg).ravel())
        else:
            position, rotation = (0.0, 0.0, 0.0), CameraLinkSpec.mount_rotation_body_camera
        specs.append(CameraLinkSpec(source=source, calibration=str(calibration), name=name,
                                    mount_position_body_m=position, mount_rotation_body_camera=rotation,
                                    pace=pace, record=record))
    if len({s.name for s in specs}) != len(specs):
        raise UsageError(f"sensing.camera_mounts: camera names must differ: {[s.name for s in specs]}")
    return tuple(specs)


def with_cameras(config: AgentConfig, specs: tuple[CameraLinkSpec, ...]) -> AgentConfig:
    """The agent's config on the camera link: its own cameras, every robot's marker colour, wall time."""
    if config.lockstep:
        raise UsageError("--camera: a camera keeps wall time; the scenario needs mode = \"realtime\"")
    colours = config.marker_colours
    if len(colours) != config.count:
        from sim.world_config import marker_colour  # the colours the world paints (and a team paints its robots)
        colours = tuple(tuple(marker_colour(j, config.count)[:3]) for j in range(config.count))
    return replace(config, sensing="vision", sensing_link="camera", cameras=specs, marker_colours=colours,
                   steer_yaw=config.steer_yaw and len(specs) == 1)
