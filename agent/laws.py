"""The built-in laws, written against the plug-in contract (agent/algorithm.py): Tron's bearing-only (eq. 20) and
bearing+distance (eq. 23) formation laws and IBVR's apparent-area law (eq. 13), each over control/'s maths."""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType

import numpy as np

from agent.algorithm import Law, Observation
from control.bearing_formation import (BearingDistanceParams, BearingFormationParams, bearing_distance_velocity,
                                       bearing_velocity_rows, unit_row)
from agent.flocking_law import FlockingLaw
from control.ibvr import IbvrParams, SphereCamera, apparent_area_px2, ibvr_velocity

_NO_BEARING = (math.nan, math.nan, math.nan)  # a neighbour's bearing to me that is not (freshly) shared


class FormationLaw(Law):
    """What the formation laws precompute from the desired formation: bearings and distances to each neighbour."""

    def setup(self) -> None:
        me = self.desired_positions_m[self.agent_id]
        self.desired_bearing: dict[int, tuple[float, float, float]] = {}
        self.desired_distance_m: dict[int, float] = {}
        for j in self.neighbours:
            delta = self.desired_positions_m[j] - me
            dist = float(np.linalg.norm(delta))
            if dist < 1e-9:
                raise ValueError(f"agents {self.agent_id} and {j} share a desired position")
            self.desired_bearing[j] = tuple(float(c) for c in delta / dist)
            self.desired_distance_m[j] = dist

    def mutual_bearings(self, obs: Observation) -> list[tuple[float, float, float] | None]:
        """Each measured neighbour's own bearing to me (t~_ji, world frame) from its fresh share, or None."""
        me, shares = self.agent_id, obs.shares
        out = []
        for m in obs.measurements:
            share = shares.get(m.neighbour)
            out.append(None if share is None else share.bearing_to(me))
        return out


class BearingLaw(FormationLaw):
    """Tron eq. 20: u_i = k Σ_j (P(t~_ij) t*_ij - P(t~_ji) t*_ji) over the measured neighbours (params: gain)."""

    def setup(self) -> None:
        super().setup()
        BearingFormationParams(self.params["gain"], self.dimension)  # checks gain and dimension once
        self._gain = float(self.params["gain"])
        self._planar = self.dimension == 2
        # the desired bearing as eq. 20's kernel takes it (unit, z dropped in 2-D)
        self._desired_unit = {j: unit_row(b, self._planar) for j, b in self.desired_bearing.items()}
        self._desired_units_view = MappingProxyType(self._desired_unit)

    @property
    def gain(self) -> float:
        return self._gain

    @property
    def planar(self) -> bool:
        return self._planar

    def desired_unit(self, neighbour: int) -> tuple[float, float, float] | None:
        """t*_ij as eq. 20's kernel takes it (unit, z dropped in 2-D), None when it has none."""
        return self._desired_unit[neighbour]

    @property
    def desired_units(self) -> Mapping[int, tuple[float, float, float] | None]:
        """`desired_unit` of every neighbour, read-only (the batch law reads a hundred rows a step)."""
        return self._desired_units_view

    def velocity(self, obs: Observation) -> tuple[float, float, float]:
        """Tron eq. 20 in floats on rows built here (the public function checks its inputs; these need no check)."""
        rows = obs.measurements
        units = [self._desired_unit[m.neighbour] for m in rows]
        v = bearing_velocity_rows([m.bearing_world for m in rows], units, self.mutual_bearings(obs), self._gain,
                                  self._planar)
        return v


class BearingDistanceLaw(FormationLaw):
    """Tron eq. 23: eq. 20 plus distance terms on the range edges (params: gain, distance_gain, range_neighbours)."""

    def setup(self) -> None:
        super().setup()
        self._params = BearingDistanceParams(self.params["gain"], self.params["distance_gain"], self.dimension)
        self._range_neighbours = frozenset(self.params.get("range_neighbours", ()))

    def velocity(self, obs: Observation) -> tuple[float, float, float]:
        """Tron eq. 23 on the measured neighbours; ranges count only on range edges."""
        rows = obs.measurements
        desired = [self.desired_bearing[m.neighbour] for m in rows]
        ranges = [m.range_m if m.neighbour in self._range_neighbours else math.nan for m in rows]
        dist = [self.desired_distance_m[m.neighbour] for m in rows]
        mutual = self.mutual_bearings(obs)
        return bearing_distance_velocity(np.array([m.bearing_world for m in rows]), np.array(desired),
                                         np.array([_NO_BEARING if b is None else b for b in mutual]),
                                         np.array(ranges), np.array(dist), self._params)


class IbvrLaw(FormationLaw):
    """IBVR eq. 13 on apparent areas (eq. 4: s = pi r^2 f^2 / d^2), summed over the measured edges (world frame).

    params: gain, the linearised gain (1/s) at the desired distance: per edge kappa = gain d*^7 / (2 A^2),
    A = pi r^2 f^2, since near d* eq. 13 gives |u| ~ 2 kappa A^2 (d - d*) / d*^7; marker_radius_m. The relative
    position z of eq. 5 is the measured bearing times the measured range.
    """

    def setup(self) -> None:
        super().setup()
        self._gain = float(self.params["gain"])
        self._marker_radius_m = float(self.params["marker_radius_m"])
        if not (self._gain > 0 and self._marker_radius_m > 0):
            raise ValueError(f"ibvr needs gain > 0 and marker_radius_m > 0: got {self._gain}, {self._marker_radius_m}")

    def velocity(self, obs: Observation) -> tuple[float, float, float]:
        """IBVR eq. 13, per measured edge, from the frame's apparent areas."""
        camera = SphereCamera(self._marker_radius_m, obs.focal_px)
        strength = (camera.true_area_m2 * camera.focal_px ** 2) ** 2
        velocity = np.zeros(3)
        for m in obs.measurements:
            d_star = self.desired_distance_m[m.neighbour]
            kappa = self._gain * d_star ** 7 / (2.0 * strength)
            z = (np.asarray(m.bearing_world) * m.range_m)[None, :]
            velocity += ibvr_velocity(z, np.array([m.apparent_area_px2]),
                                      np.atleast_1d(apparent_area_px2(d_star, camera)),
                                      IbvrParams(kappa, camera, self.dimension))
        return velocity


BUILTIN_LAWS: dict[str, type[Law]] = {"bearing": BearingLaw, "bearing_distance": BearingDistanceLaw, "ibvr": IbvrLaw,
                                      "flocking": FlockingLaw}
