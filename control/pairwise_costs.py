"""Tron's pairwise costs phi_ij(x_i, x_j, y_ij) with gradients in x_i, x_j, y_ij (eq. 13, 16, 18-20, 22, 23, distance-only)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from control.reshaping import CosineReshaping, Reshaping
from control.so3 import geodesic_distance, vee


@dataclass(frozen=True)
class PairwiseTerms:
    """Per directed edge (i, j): phi_ij, grad_{x_i} phi_ij, grad_{x_j} phi_ij (E x n) and grad_{y_ij} phi_ij (E,) or None.

    For rotation states the gradients are body-frame vectors w of the tangent R hat(w) (metric of Tron eq. 27).
    """

    value: np.ndarray
    grad_i: np.ndarray
    grad_j: np.ndarray
    grad_y: np.ndarray | None


def _unit(vectors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    length = np.linalg.norm(vectors, axis=1)
    if np.any(length < 1e-12):
        raise ValueError("pairwise cost evaluated at coincident positions")
    return vectors / length[:, None], length


@dataclass(frozen=True)
class RotationCost:
    """Tron eq. 13: phi_ij(R_i, R_j) = f_R(d_SO(3)(R_i R_j^T, R~_ij)), f_R of eq. 15 by default (b = 2)."""

    measured_relative: np.ndarray
    reshaping: Reshaping = field(default_factory=lambda: Reshaping("tron", 2.0))
    manifold: str = "so3"

    def terms(self, x_i: np.ndarray, x_j: np.ndarray, y_ij: np.ndarray | None = None) -> PairwiseTerms:
        """SO(3)^E x SO(3)^E -> PairwiseTerms: gradients via the logarithm map (eq. 30-31) and the chain rule."""
        predicted = x_i @ np.swapaxes(x_j, -1, -2)
        theta = geodesic_distance(self.measured_relative, predicted)
        # d theta along R_i exp(hat(w)) is w . vee(M) / sin(theta), M = R_j^T R~^T R_i; along R_j the sign flips.
        m = np.swapaxes(x_j, -1, -2) @ np.swapaxes(self.measured_relative, -1, -2) @ x_i
        safe = np.where(theta < 1e-8, 1.0, theta)
        theta_over_sin = np.where(theta < 1e-8, 1.0, safe / np.sin(safe))
        weight = self.reshaping.derivative_over_x(theta) * theta_over_sin
        grad_i = weight[:, None] * vee(m)
        return PairwiseTerms(self.reshaping.value(theta), grad_i, -grad_i, None)


@dataclass(frozen=True)
class BearingLocalizationCost:
    """Tron eq. 16 + 22: phi_ij(T_i, T_j, lambda_ij) = f_T(||T_j - T_i - lambda_ij R_i^T t~_ij||) [+ f_D(lambda_ij - lambda~_ij)].

    rotations (E, 3, 3) are the known R_i of each edge's source, measured_bearings (E, 3) t~_ij in i's frame,
    measured_distances (E,) lambda~_ij or NaN where no range is measured (those edges keep the eq. 17 constraint).
    """

    rotations: np.ndarray
    measured_bearings: np.ndarray
    reshaping: Reshaping = field(default_factory=Reshaping)
    measured_distances: np.ndarray | None = None
    distance_reshaping: Reshaping = field(default_factory=Reshaping)
    manifold: str = "euclidean"

    def world_bearings(self) -> np.ndarray:
        """() -> R^{E x 3}: R_i^T t~_ij, the measured bearings rotated to the world frame."""
        return np.einsum("eji,ej->ei", self.rotations, self.measured_bearings)

    def ranged(self) -> np.ndarray:
        """() -> bool^E: edges with a distance measurement (eq. 22 applies, eq. 17 does not)."""
        if self.measured_distances is None:
            return np.zeros(len(self.measured_bearings), dtype=bool)
        return np.isfinite(self.measured_distances)

    def terms(self, x_i: np.ndarray, x_j: np.ndarray, y_ij: np.ndarray) -> PairwiseTerms:
        """R^{E x 3} x R^{E x 3} x R^E -> PairwiseTerms of eq. 16 (+ 22)."""
        direction = self.world_bearings()
        residual = x_j - x_i - y_ij[:, None] * direction
        norm = np.linalg.norm(residual, axis=1)
        weighted = self.reshaping.derivative_over_x(norm)[:, None] * residual
        value = self.reshaping.value(norm)
        grad_y = -np.sum(weighted * direction, axis=1)
        ranged = self.ranged()
        if np.any(ranged):
            gap = np.where(ranged, y_ij - np.nan_to_num(self.measured_distances), 0.0)
            value = value + np.where(ranged, self.distance_reshaping.value(gap), 0.0)
            grad_y = grad_y + np.where(ranged, self.distance_reshaping.derivative(gap), 0.0)
        return PairwiseTerms(value, -weighted, weighted, grad_y)


@dataclass(frozen=True)
class BearingFormationCost:
    """Tron eq. 18-20 (+ 23): phi_ij(T_i, T_j) = lambda_ij f_C(c_ij) [+ f_D(lambda_ij c_ij - lambda*_ij)], c_ij = t_ij . t~_ij.

    desired_bearings (E, 3) t_ij in the world frame; desired_distances (E,) lambda*_ij or NaN (no eq. 23 term).
    t~_ij and lambda_ij are computed from the states (the measurements of the physical formation).
    """

    desired_bearings: np.ndarray
    cosine_reshaping: CosineReshaping = field(default_factory=CosineReshaping)
    desired_distances: np.ndarray | None = None
    distance_reshaping: Reshaping = field(default_factory=Reshaping)
    manifold: str = "euclidean"

    def terms(self, x_i: np.ndarray, x_j: np.ndarray, y_ij: np.ndarray | None = None) -> PairwiseTerms:
        """R^{E x 3} x R^{E x 3} -> PairwiseTerms; grad_{T_i} = -f_C(c) t~ - f_C'(c)(I - t~ t~^T) t (eq. 20)."""
        measured, length = _unit(x_j - x_i)
        desired = self.desired_bearings
        c = np.sum(measured * desired, axis=1)
        f_c = self.cosine_reshaping.value(c)
        f_c_prime = self.cosine_reshaping.derivative(c)
        tangent = desired - c[:, None] * measured
        grad_i = -f_c[:, None] * measured - f_c_prime[:, None] * tangent
        value = length * f_c
        if self.desired_distances is not None:
            ranged = np.isfinite(self.desired_distances)
            gap = np.where(ranged, length * c - np.nan_to_num(self.desired_distances), 0.0)
            value = value + np.where(ranged, self.distance_reshaping.value(gap), 0.0)
            grad_i = grad_i - np.where(ranged, self.distance_reshaping.derivative(gap), 0.0)[:, None] * desired
        return PairwiseTerms(value, grad_i, -grad_i, None)


@dataclass(frozen=True)
class DistanceFormationCost:
    """Distance-only formation: phi_ij(T_i, T_j) = f_D(||T_j - T_i|| - d*_ij), the squared distance error for f_D = x^2."""

    desired_distances: np.ndarray
    reshaping: Reshaping = field(default_factory=Reshaping)
    manifold: str = "euclidean"

    def terms(self, x_i: np.ndarray, x_j: np.ndarray, y_ij: np.ndarray | None = None) -> PairwiseTerms:
        """R^{E x 3} x R^{E x 3} -> PairwiseTerms; grad_{T_j} = f_D'(||e|| - d*) e / ||e||."""
        measured, length = _unit(x_j - x_i)
        gap = length - self.desired_distances
        grad_j = self.reshaping.derivative(gap)[:, None] * measured
        return PairwiseTerms(self.reshaping.value(gap), -grad_j, grad_j, None)
