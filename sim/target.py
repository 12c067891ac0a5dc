"""The moving target of [target]: its path (circle | line | random_walk, seeded) and every robot's noisy measurement."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

PATHS = ("circle", "line", "random_walk")


@dataclass(frozen=True)
class TargetSpec:
    """A planar target (x, y in the world ENU frame, metres), measured every `every_steps` control steps.

    random_walk: x(k+1) = x(k) + w(k), w ~ N(0, process_noise dt I2), dt the time between measurements (a Wiener
    process of diffusion q m^2/s: B = sqrt(dt) I in the poster's x(k+1) = A x(k) + B w(k), w ~ N(0, q I2));
    circle and line move at speed_mps from center_m.
    """

    path: str = "random_walk"
    center_m: tuple[float, float] = (0.0, 0.0)
    radius_m: float = 5.0
    speed_mps: float = 0.5
    sensing_range_m: float = 1000.0
    measurement_noise_m: float = math.sqrt(10.0)  # sigma per axis: R = sigma^2 I2
    process_noise: float = 10.0                   # q of Q = q I2, per second (m^2/s)
    every_steps: int = 1
    marker_radius_m: float = 0.25                 # vision: the sphere the cameras see

    def __post_init__(self) -> None:
        if self.path not in PATHS:
            raise ValueError(f"target path must be one of {', '.join(PATHS)}: got {self.path!r}")
        if self.every_steps < 1 or self.radius_m <= 0 or self.sensing_range_m <= 0 or self.measurement_noise_m < 0:
            raise ValueError("target: every_steps >= 1, radius_m > 0, sensing_range_m > 0, measurement_noise_m >= 0")


class Target:
    """Where the target is at measurement iteration k, and what each robot in range measures of it."""

    def __init__(self, spec: TargetSpec, control_period_s: float, seed: int) -> None:
        self.spec = spec
        self.period_s = spec.every_steps * control_period_s  # time between measurement iterations
        self._walk_rng = np.random.default_rng([seed, 0x7A46, 0])
        self._noise_rng = np.random.default_rng([seed, 0x7A46, 1])
        self.iteration = -1
        self.position_m = np.asarray(spec.center_m, dtype=float)

    def iteration_at(self, step: int) -> int | None:
        """The measurement iteration taken at control step `step`, or None between measurements."""
        return step // self.spec.every_steps if step % self.spec.every_steps == 0 else None

    def advance_to(self, iteration: int) -> np.ndarray:
        """Move the target to iteration k (a random walk draws one step per iteration passed); its position."""
        s = self.spec
        while self.iteration < iteration:
            self.iteration += 1
            t = self.iteration * self.period_s
            if s.path == "random_walk":
                if self.iteration > 0:
                    w = self._walk_rng.normal(0.0, math.sqrt(s.process_noise * self.period_s), 2)
                    self.position_m = self.position_m + w
            elif s.path == "circle":
                angle = s.speed_mps * t / s.radius_m
                self.position_m = np.asarray(s.center_m) + s.radius_m * np.array([math.cos(angle), math.sin(angle)])
            else:
                self.position_m = np.asarray(s.center_m) + np.array([s.speed_mps * t, 0.0])
        return self.position_m

    def measure(self, positions_m: np.ndarray) -> list[list[float]]:
        """Per vehicle: [x, y] of the target plus N(0, sigma^2 I2) when within sensing_range_m (horizontally), else []."""
        s = self.spec
        out = []
        for p in np.asarray(positions_m, dtype=float):
            noise = self._noise_rng.normal(0.0, s.measurement_noise_m, 2)  # drawn for every vehicle: reproducible
            in_range = math.hypot(p[0] - self.position_m[0], p[1] - self.position_m[1]) <= s.sensing_range_m
            out.append((self.position_m + noise).tolist() if in_range else [])
        return out

    def measure_relative(self, positions_m: np.ndarray, rotations_world_body: np.ndarray,
                         height_m: float) -> list[tuple[list[float], float]]:
        """Per vehicle: the target as it measures it, a unit bearing in its body frame and a range, or ([], nan) out
        of sensing_range_m. The measured point is the target (x, y, height_m) with N(0, sigma^2 I2) added to x and y
        (the draws of `measure`): a robot that puts it back with its true pose, p_i + R_wb range bearing, has
        exactly the world-frame measurement `measure` gives; one that has only its own estimates has their errors."""
        out = []
        rotations = np.asarray(rotations_world_body, dtype=float)
        for p, rotation, xy in zip(np.asarray(positions_m, dtype=float), rotations, self.measure(positions_m)):
            if not xy:
                out.append(([], math.nan))
                continue
            offset_body = rotation.T @ (np.array([xy[0], xy[1], height_m]) - p)
            range_m = float(np.linalg.norm(offset_body))
            if not range_m > 0.0:  # the robot is on the measured point: no bearing
                out.append(([], math.nan))
                continue
            out.append(((offset_body / range_m).tolist(), range_m))
        return out
