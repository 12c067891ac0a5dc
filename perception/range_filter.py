"""Kalman smoothing of a neighbour's range (IBVR seed, "Kalman Filter": process noise Q and measurement noise R)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.kalman import KalmanFilter


@dataclass(frozen=True)
class RangeFilterParams:
    """Constant-velocity range model: white-acceleration spectral density Q (m^2/s^3), measurement variance R (m^2).

    R may also be given relative to range (the marker's range error grows ~ d^2): R_eff = R + (rel_std d)^2.
    """

    process_noise_m2ps3: float = 0.5
    measurement_variance_m2: float = 1e-4
    measurement_std_rel: float = 0.01
    initial_velocity_std_mps: float = 1.0

    def __post_init__(self) -> None:
        for name in ("process_noise_m2ps3", "measurement_variance_m2", "initial_velocity_std_mps"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be > 0: got {value}")
        if not (math.isfinite(self.measurement_std_rel) and self.measurement_std_rel >= 0.0):
            raise ValueError(f"measurement_std_rel must be >= 0: got {self.measurement_std_rel}")


class RangeKalman:
    """x = [range_m, range_rate_mps]; predict(dt_s) with the discrete white-noise-acceleration Q, update(range_m)."""

    def __init__(self, params: RangeFilterParams = RangeFilterParams()) -> None:
        self.params = params
        self._filter = KalmanFilter(dim_x=2, dim_z=1)
        self._filter.H = np.array([[1.0, 0.0]])
        self.initialised = False

    def predict(self, dt_s: float) -> None:
        """x_k|k-1 = F x, P = F P F^T + Q, F = [[1, dt], [0, 1]], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]]."""
        if not (math.isfinite(dt_s) and dt_s >= 0.0):
            raise ValueError(f"dt_s must be finite and >= 0: got {dt_s}")
        if not self.initialised:
            return
        q = self.params.process_noise_m2ps3
        self._filter.F = np.array([[1.0, dt_s], [0.0, 1.0]])
        self._filter.Q = q * np.array([[dt_s**3 / 3.0, dt_s**2 / 2.0], [dt_s**2 / 2.0, dt_s]])
        self._filter.predict()

    def update(self, range_m: float) -> float:
        """Fold in one measured range (NaN is skipped); returns the smoothed range."""
        if not math.isfinite(range_m):
            return self.range_m
        variance = self.params.measurement_variance_m2 + (self.params.measurement_std_rel * range_m) ** 2
        if not self.initialised:
            self._filter.x = np.array([[range_m], [0.0]])
            self._filter.P = np.diag([variance, self.params.initial_velocity_std_mps**2])
            self.initialised = True
            return range_m
        self._filter.R = np.array([[variance]])
        self._filter.update(np.array([[range_m]]))
        return self.range_m

    @property
    def range_m(self) -> float:
        return float(self._filter.x[0, 0]) if self.initialised else math.nan

    @property
    def range_rate_mps(self) -> float:
        return float(self._filter.x[1, 0]) if self.initialised else math.nan
