"""One agent's estimate-and-control stage: measured bearings to the world frame, the observation the plug-ins see,
the estimators and the law (agent/algorithm.py), and the holds that belong to them (the runtime's failsafes about
state, link and staleness decide before this stage is asked)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.algorithm import (Measurement, Observation, Plugin, Share, TargetMeasurement, checked_share_values,
                             checked_velocity)
from agent.config import AgentConfig
from agent.links.readings import SenseReading, VehicleReading
from agent.neighbours import NeighbourTable
from agent.plugins import make_estimators, make_law
from agent.formation_heading import FormationHeading
from agent.laws import BearingLaw
from agent.localization import BearingLocalization
from agent.rotation_consensus import RotationConsensus
from agent.safety_filter import FollowTarget, SafetyFilter, qp_times_ms
from control.saturation import saturate_speed

MAX_REASON_CHARS = 200
_new_tuple = tuple.__new__


@dataclass
class Command:
    """What the control stage decided for this tick."""

    velocity_world_mps: np.ndarray
    hold: bool
    reason: str = ""
    yaw_rate_rps: float = 0.0  # vision: centre steering, also while halted (to find a lost neighbour again)


def failure_reason(who: str, exc: Exception) -> str:
    text = f"{who} raised {type(exc).__name__}: {exc}"
    return text if len(text) <= MAX_REASON_CHARS else text[:MAX_REASON_CHARS - 3] + "..."


class ControlStage:
    """The estimators and the law one agent runs, with what the stage precomputes (checked once, not per tick)."""

    def __init__(self, config: AgentConfig) -> None:
        self.config = config
        self.law = make_law(config)
        self.estimators = make_estimators(config)
        self._law_name = type(self.law).__name__
        # rotation = consensus: the law's velocity is in the common frame; the vehicle takes it in its odometry's
        self._common_frame = next((e for e in self.estimators if isinstance(e, RotationConsensus)), None)
        self._localization = next((e for e in self.estimators if isinstance(e, BearingLocalization)), None)
        self._heading = next((e for e in self.estimators if isinstance(e, FormationHeading)), None)
        # the stages that share something: the built-in laws share nothing, so their tick skips the whole call
        self._sharing = [p for p in (*self.estimators, self.law) if type(p).share is not Plugin.share]
        self._graph = frozenset(config.neighbours)
        self._rotation_of_rows = None  # the rotation whose rows `_rotation_rows` holds
        self._rotation_rows: list[tuple[float, float, float]] = []
        self._contact = None
        self._follow = FollowTarget(config) if config.follow == "target" else None
        # the flocking law keeps its own barrier; what follow adds to it passes the same barrier as a filter
        self._safety = (SafetyFilter(config) if config.safety == "cbf" or (self._follow and config.law == "flocking")
                        else None)
        self._qp_solvers = [q for q in (getattr(self.law, "solver", None), getattr(self._safety, "solver", None))
                            if hasattr(q, "solve_times_s")]
        self.errors = 0  # ticks on which a plug-in raised or returned something unusable
        # the law when a process may evaluate it for all its agents in one call (agent.laws_batch): the built-in
        # bearing law alone, nothing between it and the speed limit; None keeps the per-agent path
        self.batch_law = (self.law if type(self.law) is BearingLaw and config.sensing != "vision"
                          and not (self._follow or self._safety or self._common_frame) else None)
        if config.sensing == "vision":  # perception pulls in OpenCV and scipy: only robots that see pay for them
            from agent.vision_control import VisualContact
            self._contact = VisualContact(config.neighbours, config.steer_yaw, config.max_yaw_rate_rps)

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

    def observe(self, time_s: float, state: VehicleReading, sense: SenseReading,
                world: list[tuple[float, float, float]], table: NeighbourTable) -> tuple[Observation, str]:
        """What the law sees this tick: own state, the live graph neighbours measured, their fresh shares, after
        every estimator's stage; and why an estimator failed ("" when none did: then the robot holds)."""
        live = table.live()
        live_set = table.live_set()
        graph = self._graph
        new = _new_tuple  # the NamedTuples' generated __new__ costs a Python frame each, 12 a tick
        measurements = tuple([new(Measurement, (m.neighbour, b, m.range_m, m.apparent_area_px2))
                              for m, b in zip(sense.measurements, world)
                              if m.neighbour in live_set and m.neighbour in graph])
        staleness_s = self.config.staleness_s
        lockstep = self.config.lockstep  # sim time is every robot's clock: a share's own time_s is ours too
        shares = {}
        entries = table.entries
        for j in live:
            entry = entries[j]
            age_s = time_s - entry.received_s
            share = entry.share
            if age_s <= staleness_s and share is not None:
                shares[j] = new(Share, (share.values, age_s, share.bearings,
                                        share.time_s if lockstep else entry.received_s))
        target = (TargetMeasurement(sense.target_k, None, sense.target_bearing_body, sense.target_range_m)
                  if sense.target_k >= 0 else None)
        obs = Observation(time_s, state.step, state.position_m, state.velocity_world_mps,
                          state.rotation_world_body, measurements, shares, sense.focal_px, target=target,
                          nearby=sense.proximity)
        for estimator in self.estimators:
            try:
                estimated = estimator.estimate(obs)
                if not isinstance(estimated, Observation):
                    raise ValueError(f"estimate() returned {type(estimated).__name__}, expected an Observation")
            except Exception as exc:  # noqa: BLE001 - a failing plug-in holds the robot, never kills it
                self.errors += 1
                return obs, failure_reason(type(estimator).__name__, exc)
            obs = estimated
        return obs, ""

    def command(self, obs: Observation, live: list[int]) -> Command:
        """The law's velocity for the live measured neighbours (saturated), or a hold naming why there is none:
        no live neighbour measured, lost visual contact, a law that raised or returned something unusable."""
        if not obs.measurements:
            return Command(np.zeros(3), True, "no live neighbour measured")
        yaw_rate = 0.0
        if self._contact is not None:
            rows = obs.measurements
            bearings, attitude = np.array([m.bearing_world for m in rows]), obs.rotation_world_body
            if self._common_frame is not None:  # steer in the odometry frame: the common one turns as it settles
                to_odometry = self._odometry_from_law()
                bearings, attitude = bearings @ to_odometry.T, to_odometry @ np.asarray(attitude)
            missing, yaw_rate = self._contact.update(rows, bearings, set(live), attitude)
            if missing:
                return Command(np.zeros(3), True, f"lost visual contact with {missing}", yaw_rate)
        if self._common_frame is not None and not self._common_frame.settled:
            return Command(np.zeros(3), True, "rotation consensus not settled", yaw_rate)
        try:
            v = checked_velocity(self.law.velocity(obs), self._law_name)
            if self._follow is not None:
                v = np.asarray(v) + self._follow.velocity(obs)
            if self._safety is not None:
                v = self._safety.filter(np.asarray(v, dtype=float), obs)
        except Exception as exc:  # noqa: BLE001 - a failing law holds the robot with the reason, never kills it
            self.errors += 1
            return Command(np.zeros(3), True, failure_reason(self._law_name, exc), yaw_rate)
        if self._common_frame is not None:
            v = self._odometry_from_law() @ np.asarray(v, dtype=float)
        return Command(saturate_speed(v, self.config.max_speed_mps), False, "", yaw_rate)

    def _odometry_from_law(self) -> np.ndarray:
        """rotation = consensus: the law's frame (common frame turned to the formation heading) -> the odometry's."""
        law_to_common = self._heading.common_from_law() if self._heading is not None else np.eye(3)
        return self._common_frame.rotation @ law_to_common

    def estimates_for_status(self) -> dict[str, list[float]]:
        """What the built-in estimators tell the supervisor (StatusMsg fields): R_i, row-major, and T_i; {} when
        none runs."""
        out = {}
        if self._common_frame is not None:
            out["estimated_rotation"] = self._common_frame.rotation.ravel().tolist()
        if self._localization is not None and self._localization.position_m is not None:
            out["estimated_position_m"] = self._localization.position_m.tolist()
        return out

    def qp_times_for_status(self) -> dict:
        """The QP solve times (flocking's pose-sync QP, the safety filter) as StatusMsg fields; {} without a QP."""
        if not self._qp_solvers:
            return {}
        p50, p99, solves = qp_times_ms(self._qp_solvers)
        return {"qp_ms_p50": p50, "qp_ms_p99": p99, "qp_solves": solves}

    def share_values(self, obs: Observation) -> tuple[dict[str, tuple[float, ...]], str]:
        """What the estimators and the law share this tick ({} when none), and a failure reason ("" when none)."""
        values: dict[str, tuple[float, ...]] = {}
        for plugin in self._sharing:
            name = type(plugin).__name__
            try:
                own = checked_share_values(plugin.share(obs), name)
                clash = values.keys() & own.keys()
                if clash:
                    raise ValueError(f"share() names {sorted(clash)} already shared by an earlier stage")
            except Exception as exc:  # noqa: BLE001 - a failing plug-in holds the robot, never kills it
                self.errors += 1
                return {}, failure_reason(name, exc)
            values.update(own)
        return values, ""
