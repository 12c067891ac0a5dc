"""Collaborative-carrying scenarios (carry-*.toml): schema, loader, and the world, brain and reference they give."""

from __future__ import annotations

import math
import tomllib
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from control.carry_mpc import NavigationMPCParams
from control.carry_velocity import CarryCascade, CarryParams, DisplacementMPCParams
from deploy.scenario import ScenarioError
from sim.carry_world import CarryWorldParams

SCENARIO_DIR = Path(__file__).resolve().parents[2] / "scenarios"
OBJECT_HEIGHT_M = 0.45  # carrying height of the object centre the brain holds


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class CircleReference(_Strict):
    kind: Literal["circle"] = "circle"
    radius_m: float = Field(0.5, gt=0)
    period_s: float = Field(180.0, gt=0)
    theta0_rad: float = math.pi / 2
    orientations: list[Literal["fixed", "rotating"]] = ["fixed", "rotating"]


class GoalReference(_Strict):
    kind: Literal["goal"] = "goal"
    goal_xy_m: tuple[float, float]
    theta_rad: float = math.pi / 2


class OperatorReference(_Strict):
    kind: Literal["operator"] = "operator"


class Obstacle(_Strict):
    xy_m: tuple[float, float]
    radius_m: float = Field(0.15, gt=0)
    clearance_m: float = Field(..., gt=0, description="d of eq. 4.13: minimum formation-centre distance")


class Push(_Strict):
    at_s: float = Field(..., ge=0, description="carrying time of the push")
    dx_m: float = 0.05
    dy_m: float = 0.0
    hold_s: float = Field(10.0, gt=0)


class DataCut(_Strict):
    base: int = Field(..., ge=0, le=2)
    at_s: float = Field(..., ge=0)
    duration_s: float = Field(1.0, gt=0)


class CarryScenario(_Strict):
    """One carry-*.toml file."""

    name: str
    description: str = ""
    duration_s: float = Field(..., gt=0, description="carrying phase length, after the start procedure")
    setup_timeout_s: float = Field(60.0, gt=0)
    object_xy_m: tuple[float, float] = (0.0, 0.0)
    side_m: float = Field(0.9, gt=0)
    reference: CircleReference | GoalReference | OperatorReference = Field(..., discriminator="kind")
    obstacle: Obstacle | None = None
    push: Push | None = None
    data_cut: DataCut | None = None
    mocap_noise_m: float = Field(0.0, ge=0)
    reference_preview: bool = Field(True, description="give the navigation MPC the reference over its horizon "
                                                      "(false: the current reference held, as in eq. 4.11)")
    displacement_r: tuple[float, float, float, float, float, float] = Field(
        (0.5, 0.5, 0.5, 0.1, 0.1, 0.1), description="R of eq. 4.16; the thesis' 4 on rotation turns the box too slowly")
    obstacle_influence_m: float | None = Field(0.4, gt=0)
    seed: int = 1


def load_carry_scenario(name_or_path: str | Path) -> CarryScenario:
    """A scenario by name (scenarios/NAME.toml) or path; a missing file, bad TOML or a wrong key or value raises
    ScenarioError (a ValueError) in one line naming it."""
    path = Path(name_or_path)
    if not path.suffix:
        path = SCENARIO_DIR / f"{name_or_path}.toml"
    try:
        return CarryScenario(**tomllib.loads(path.read_text()))
    except FileNotFoundError:
        raise ScenarioError(f"no carry scenario {str(name_or_path)!r}: expected {path}") from None
    except tomllib.TOMLDecodeError as error:
        raise ScenarioError(f"{path.name}: not valid TOML: {error}") from None
    except ValidationError as error:
        first = error.errors()[0]
        raise ScenarioError(f"{path.name}: {'.'.join(str(p) for p in first['loc'])}: {first['msg']}") from None


def scenario_legs(s: CarryScenario) -> list[str | None]:
    """The legs of a run: each circle orientation in turn, else one leg (None)."""
    return s.reference.orientations if isinstance(s.reference, CircleReference) else [None]


def reference_fn(s: CarryScenario, orientation: str | None):
    """reference(t_s) -> (3,) formation pose [x, y, theta] at carrying time t_s; None when the operator steers."""
    ref = s.reference
    if isinstance(ref, CircleReference):
        w = 2 * math.pi / ref.period_s
        spin = w if orientation == "rotating" else 0.0
        return lambda t: np.array([ref.radius_m * math.cos(w * t), ref.radius_m * math.sin(w * t),
                                   ref.theta0_rad + spin * t])
    if isinstance(ref, GoalReference):
        goal = np.array([*ref.goal_xy_m, ref.theta_rad])
        return lambda t: goal
    return None


def world_params(s: CarryScenario) -> CarryWorldParams:
    """The MuJoCo world of a scenario: a circle starts the object on the circle at (radius, 0)."""
    object_xy = (s.reference.radius_m, 0.0) if isinstance(s.reference, CircleReference) else s.object_xy_m
    theta0 = s.reference.theta0_rad if isinstance(s.reference, CircleReference) else math.pi / 2
    return CarryWorldParams(side_m=s.side_m, object_xy_m=object_xy, object_yaw_rad=theta0,
                            obstacle_xy_m=s.obstacle.xy_m if s.obstacle else None,
                            obstacle_radius_m=s.obstacle.radius_m if s.obstacle else 0.15)


def make_cascade(s: CarryScenario, wp: CarryWorldParams) -> CarryCascade:
    """The formation brain (cascaded MPC) for a scenario's world, with its obstacle if any."""
    params = CarryParams(side_m=s.side_m, grasp_points_m=tuple(map(tuple, wp.grasp_points_in_object())),
                         arm_home_m=tuple(wp.arm_home_in_base()), object_height_m=OBJECT_HEIGHT_M,
                         displacement=DisplacementMPCParams(r=tuple(s.displacement_r)),
                         navigation=NavigationMPCParams(influence_clearance_m=s.obstacle_influence_m))
    cascade = CarryCascade(params, reference_preview=s.reference_preview)
    if s.obstacle:
        cascade.obstacles = [(*s.obstacle.xy_m, s.obstacle.clearance_m)]
    return cascade
