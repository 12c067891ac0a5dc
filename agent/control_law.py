"""One agent's estimate and control stage: measured bearings to the world frame, then Tron's laws (eq. 7, 18-20,
23) or IBVR's (eq. 13) on the live neighbours, as a velocity command (failsafes decide before it is asked)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from agent.config import AgentConfig
from agent.neighbours import NeighbourTable
from agent.vehicle import SenseReading, VehicleReading
from control.bearing_formation import (BearingDistanceParams, BearingFormationParams, bearing_distance_velocity,
                                       bearing_velocity_rows, unit_row)
from control.saturation import saturate_speed

_NO_BEARING = (math.nan, math.nan, math.nan)  # a neighbour's bearing to me that is not (freshly) shared


@dataclass
class Command:
    """What the control stage decided for this tick."""

    velocity_world_mps: np.ndarray
    hold: bool
    reason: str = ""
    yaw_rate_rps: float = 0.0  # vision: centre steering, also while halted (to find a lost neighbour again)


class ControlLaw:
    """The law one agent runs, with what it precomputes from the desired formation (checked once, not per tick)."""

    def __init__(self, config: AgentConfig) -> None:
        self.config = config
        desired = np.asarray(config.desired_positions_m, dtype=float)
        me = desired[config.agent_id]
        self._desired_bearing = {}
        self._desired_distance = {}
        self._desired_unit = {}  # the desired bearing as eq. 20's kernel takes it (unit, z dropped in 2-D)
        for j in config.neighbours:
            delta = desired[j] - me
            dist = float(np.linalg.norm(delta))
            if dist < 1e-9:
                raise ValueError(f"agents {config.agent_id} and {j} share a desired position")
            self._desired_bearing[j] = tuple(float(c) for c in delta / dist)
            self._desired_unit[j] = unit_row(self._desired_bearing[j], config.dimension == 2)
            self._desired_distance[j] = dist
        # the law's parameters are checked once, not at every tick
        self._bearing_params = BearingFormationParams(config.gain, config.dimension)
        self._distance_params = (BearingDistanceParams(config.gain, config.distance_gain, config.dimension)
                                 if config.law == "bearing_distance" else None)
        self._rotation_of_rows = None  # the rotation whose rows `_rotation_rows` holds
        self._rotation_rows: list[tuple[float, float, float]] = []
        self._range_neighbours = frozenset(config.range_neighbours)
        self._contact = None
        if config.sensing == "vision":  # perception pulls in OpenCV and scipy: only robots that see pay for them
            from agent.vision_control import VisualContact
            self._contact = VisualContact(self._desired_bearing, config.steer_yaw, config.max_yaw_rate_rps)

    def bearings_world(self, state: VehicleReading | None,
                       sense: SenseReading | None) -> list[tuple[float, float, float]] | None:
        """Each measured body-frame bearing rotated to the world frame (R_wb b), in floats: one per measurement.

        The rotation's rows are converted once per rotation object (a point robot's never changes).
        """
        if state is None or sense is None:
            return None
        rotation = state.rotation_world_body
        if rotation is not self._rotation_of_rows:
            self._rotation_of_rows = rotation
            self._rotation_rows = [tuple(row) for row in np.asarray(rotation, dtype=float).tolist()]
        (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = self._rotation_rows
        world = []
        for m in sense.measurements:
            b = m.bearing_body  # 3 floats (geometric sensing) or an array (vision)
            x, y, z = b if type(b) is tuple else (float(b[0]), float(b[1]), float(b[2]))
            world.append((r00 * x + r01 * y + r02 * z, r10 * x + r11 * y + r12 * z, r20 * x + r21 * y + r22 * z))
        return world

    def command(self, time_s: float, state: VehicleReading, sense: SenseReading,
                world: list[tuple[float, float, float]], table: NeighbourTable) -> Command:
        """The law's velocity for the live measured neighbours (Tron eq. 20 / 23, or IBVR eq. 13 in vision), or a hold
        naming why there is none (no live neighbour measured, lost visual contact)."""
        cfg = self.config
        live = set(table.live())
        picked = [(m, b) for m, b in zip(sense.measurements, world)
                  if m.neighbour in live and m.neighbour in self._desired_bearing]
        if not picked:
            return Command(np.zeros(3), True, "no live neighbour measured")
        rows = [m for m, _ in picked]
        bearings = [b for _, b in picked]
        yaw_rate = 0.0
        if cfg.sensing == "vision":
            missing, yaw_rate = self._contact.update(rows, np.array(bearings), live, state.rotation_world_body)
            if missing:
                return Command(np.zeros(3), True, f"lost visual contact with {missing}", yaw_rate)
        if cfg.law == "ibvr":
            from agent.vision_control import ibvr_velocity_from_vision
            v = ibvr_velocity_from_vision(rows, np.array(bearings), self._desired_distance, sense.focal_px,
                                          cfg.marker_radius_m, cfg.gain, cfg.dimension)
            return Command(saturate_speed(v, cfg.max_speed_mps), False, "", yaw_rate)
        mutual_of = table.mutual_bearing_world
        mutual = [mutual_of(m.neighbour, cfg.agent_id, time_s, cfg.staleness_s) for m in rows]  # None: unshared
        if cfg.law == "bearing_distance":
            desired = [self._desired_bearing[m.neighbour] for m in rows]
            ranges = [m.range_m if m.neighbour in self._range_neighbours else math.nan for m in rows]
            dist = [self._desired_distance[m.neighbour] for m in rows]
            v = bearing_distance_velocity(np.array(bearings), np.array(desired),
                                          np.array([_NO_BEARING if b is None else b for b in mutual]),
                                          np.array(ranges), np.array(dist), self._distance_params)
        else:  # eq. 20 in floats on rows built here (the public function checks its inputs; these need no check)
            units = [self._desired_unit[m.neighbour] for m in rows]
            v = bearing_velocity_rows(bearings, units, mutual, cfg.gain, cfg.dimension == 2)
        return Command(saturate_speed(v, cfg.max_speed_mps), False, "", yaw_rate)
