"""An MJCF model assembled in code: options, headless visual settings, a checker floor and textured boxes."""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Iterable

STANDARD_GRAVITY_MPS2 = 9.80665


def format_values(values: Iterable[float]) -> str:
    """Space-separated MJCF attribute text for a vector of numbers."""
    return " ".join(repr(float(value)) for value in values)


@dataclass(frozen=True)
class ModelOptions:
    """Global MJCF options: integration step, integrator, gravity and offscreen buffer size."""

    timestep_s: float
    gravity_mps2: float = STANDARD_GRAVITY_MPS2
    integrator: str = "implicitfast"
    offscreen_width_px: int = 640
    offscreen_height_px: int = 480
    camera_near_clip_m: float = 0.01
    camera_far_clip_m: float = 200.0

    def __post_init__(self) -> None:
        if not self.timestep_s > 0.0:
            raise ValueError(f"timestep_s must be > 0: got {self.timestep_s}")
        if self.integrator not in ("Euler", "implicit", "implicitfast"):
            raise ValueError(
                f"integrator must be Euler, implicit or implicitfast (mj_step1/2 needs one of these): got {self.integrator!r}"
            )


@dataclass(frozen=True)
class FloorParams:
    """A checker-textured ground plane at z = 0."""

    half_size_m: float = 60.0
    checker_square_m: float = 1.0
    rgb1: tuple[float, float, float] = (0.32, 0.34, 0.38)
    rgb2: tuple[float, float, float] = (0.62, 0.63, 0.66)
    texture_px: int = 512
    # MuJoCo draws a plane as a grid of quads this far apart (the plane's third size; at most 200 a side from the
    # centre): rendering-only. At 0.1 m the 120 m floor was 400 x 400 quads and, seen from a quadrotor's 2 m, cost
    # 10-14 ms of llvmpipe CPU per 320x240 frame; at 1 m 4-5 ms (issue 31). Only the floor's grey pixels change (the
    # checker's edge marks move by a pixel here and there): no pixel of marker colour does (tests/sim/test_floor_grid.py)
    render_grid_m: float = 1.0


@dataclass(frozen=True)
class SurroundingsParams:
    """Textured boxes on a ring around the vehicles, for cameras and feature matching."""

    box_count: int = 8
    ring_margin_m: float = 4.0
    minimum_ring_radius_m: float = 6.0
    box_half_size_m: tuple[float, float, float] = (0.6, 0.6, 1.2)
    texture_px: int = 48
    random_mark_fraction: float = 0.15


# Colours of the box textures, cycled over the boxes (each box also gets random marks).
_BOX_PALETTE_RGB = (
    ((0.80, 0.25, 0.20), (0.95, 0.85, 0.30)),
    ((0.20, 0.45, 0.80), (0.90, 0.90, 0.90)),
    ((0.25, 0.65, 0.30), (0.10, 0.10, 0.10)),
    ((0.60, 0.30, 0.70), (0.95, 0.60, 0.20)),
)


class MjcfModel:
    """A <mujoco> element tree that vehicle builders add bodies, actuators and sensors to."""

    def __init__(self, model_name: str, options: ModelOptions) -> None:
        self.options = options
        self.root = ET.Element("mujoco", model=model_name)
        ET.SubElement(self.root, "compiler", angle="radian", autolimits="true")
        ET.SubElement(
            self.root,
            "option",
            timestep=repr(options.timestep_s),
            integrator=options.integrator,
            gravity=format_values((0.0, 0.0, -options.gravity_mps2)),
        )
        visual = ET.SubElement(self.root, "visual")
        ET.SubElement(visual, "quality", offsamples="0", shadowsize="0")
        ET.SubElement(
            visual,
            "global",
            offwidth=str(options.offscreen_width_px),
            offheight=str(options.offscreen_height_px),
        )
        # MJCF gives znear and zfar as fractions of the model extent: a unit extent makes them metres.
        ET.SubElement(self.root, "statistic", extent="1", center="0 0 1")
        ET.SubElement(
            visual,
            "map",
            znear=repr(options.camera_near_clip_m),
            zfar=repr(options.camera_far_clip_m),
        )
        self.asset = ET.SubElement(self.root, "asset")
        self.worldbody = ET.SubElement(self.root, "worldbody")
        self.actuator = ET.SubElement(self.root, "actuator")
        self.sensor = ET.SubElement(self.root, "sensor")
        ET.SubElement(
            self.asset,
            "texture",
            name="sky",
            type="skybox",
            builtin="gradient",
            rgb1="0.55 0.70 0.90",
            rgb2="0.95 0.95 1.0",
            width="256",
            height="256",
        )
        ET.SubElement(
            self.worldbody,
            "light",
            name="sun",
            directional="true",
            pos="0 0 20",
            dir="-0.3 -0.2 -1",
            diffuse="0.8 0.8 0.8",
        )

    def add_floor(self, params: FloorParams = FloorParams()) -> None:
        """A checker ground plane at z = 0 that colliding vehicles stand on."""
        ET.SubElement(
            self.asset,
            "texture",
            name="floor_checker",
            type="2d",
            builtin="checker",
            rgb1=format_values(params.rgb1),
            rgb2=format_values(params.rgb2),
            width=str(params.texture_px),
            height=str(params.texture_px),
            mark="edge",
            markrgb="0.1 0.1 0.1",
        )
        # One texture holds 2x2 squares, so repeating it every two squares gives the square size.
        repeats = params.half_size_m / params.checker_square_m
        ET.SubElement(
            self.asset,
            "material",
            name="floor",
            texture="floor_checker",
            texrepeat=format_values((repeats, repeats)),
        )
        ET.SubElement(
            self.worldbody,
            "geom",
            name="floor",
            type="plane",
            size=format_values((params.half_size_m, params.half_size_m, params.render_grid_m)),
            material="floor",
            contype="1",
            conaffinity="1",
        )

    def add_surroundings(
        self,
        centre_xy_m: tuple[float, float],
        spread_radius_m: float,
        params: SurroundingsParams = SurroundingsParams(),
    ) -> None:
        """Textured boxes evenly spaced on a ring just outside `spread_radius_m` of `centre_xy_m`."""
        if params.box_count < 0:
            raise ValueError(f"box_count must be >= 0: got {params.box_count}")
        ring_radius_m = max(params.minimum_ring_radius_m, spread_radius_m + params.ring_margin_m)
        half_z_m = params.box_half_size_m[2]
        for box_index in range(params.box_count):
            rgb1, rgb2 = _BOX_PALETTE_RGB[box_index % len(_BOX_PALETTE_RGB)]
            texture_name = f"box{box_index}_texture"
            ET.SubElement(
                self.asset,
                "texture",
                name=texture_name,
                type="cube",
                builtin="checker",
                rgb1=format_values(rgb1),
                rgb2=format_values(rgb2),
                width=str(params.texture_px),
                height=str(params.texture_px),
                mark="random",
                markrgb="1 1 1",
                random=repr(params.random_mark_fraction),
            )
            ET.SubElement(self.asset, "material", name=f"box{box_index}", texture=texture_name)
            azimuth_rad = 2.0 * math.pi * box_index / max(params.box_count, 1)
            ET.SubElement(
                self.worldbody,
                "geom",
                name=f"box{box_index}",
                type="box",
                size=format_values(params.box_half_size_m),
                pos=format_values(
                    (
                        centre_xy_m[0] + ring_radius_m * math.cos(azimuth_rad),
                        centre_xy_m[1] + ring_radius_m * math.sin(azimuth_rad),
                        half_z_m,
                    )
                ),
                euler=format_values((0.0, 0.0, azimuth_rad)),
                material=f"box{box_index}",
                contype="1",
                conaffinity="1",
            )

    def add_target_marker(self, position_m: tuple[float, float, float], radius_m: float,
                          rgba: tuple[float, float, float, float]) -> None:
        """[target]: a mocap body `target` with one sphere that cameras see and nothing collides with."""
        if not radius_m > 0:
            raise ValueError(f"target marker radius must be > 0: got {radius_m}")
        body = ET.SubElement(self.worldbody, "body", name="target", mocap="true", pos=format_values(position_m))
        ET.SubElement(body, "geom", name="target_marker", type="sphere", size=repr(radius_m),
                      rgba=format_values(rgba), contype="0", conaffinity="0")

    def to_xml_string(self) -> str:
        """The model as MJCF text, ready for mujoco.MjModel.from_xml_string."""
        return ET.tostring(self.root, encoding="unicode")
