"""Marker detection: eq. 35 iteration count, the sphere cone from a conic, and accuracy on rendered frames."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math

import cv2
import numpy as np
import pytest

from deploy.bench_perception import SceneParams, bench_perception
from deploy.dataset import sphere_bbox_px
from perception.camera_model import Intrinsics
from perception.marker_detection import (DetectionParams, MarkerDetector, MarkerIdentity, ransac_iterations,
                                         sphere_cone_from_conic)

INTRINSICS = Intrinsics.from_vertical_fov(90.0, 320, 240)


def test_ransac_iterations_follow_eq_35():
    assert ransac_iterations(0.99, 0.5, 5) == pytest.approx(math.log(0.01) / math.log(1 - 0.5**5))
    assert ransac_iterations(0.99, 0.0) == 0.0
    assert ransac_iterations(0.99, 1.0) == math.inf


def _sphere_conic(centre_m: np.ndarray, radius_m: float) -> np.ndarray:
    a = centre_m / np.linalg.norm(centre_m)
    cos2 = 1.0 - (radius_m / np.linalg.norm(centre_m)) ** 2
    k_inv = INTRINSICS.inverse_matrix
    return -(k_inv.T @ (np.outer(a, a) - cos2 * np.eye(3)) @ k_inv)


def test_sphere_cone_recovers_centre_direction_off_axis_where_the_ellipse_centre_does_not():
    centre = np.array([2.0, -1.2, 2.0])
    axis, alpha, asymmetry = sphere_cone_from_conic(_sphere_conic(centre, 0.2), INTRINSICS)
    assert np.linalg.norm(axis - centre / np.linalg.norm(centre)) < 1e-9
    assert alpha == pytest.approx(math.asin(0.2 / np.linalg.norm(centre)))
    assert asymmetry < 1e-9
    x0, y0, x1, y1 = sphere_bbox_px(centre, 0.2, INTRINSICS.matrix)
    ellipse_centre_ray = INTRINSICS.rays_in_camera([[(x0 + x1) / 2, (y0 + y1) / 2]])[0]
    assert np.degrees(np.arccos(ellipse_centre_ray @ axis)) > 0.2  # the naive centre is biased by more than the budget


def _draw_sphere(image: np.ndarray, centre: np.ndarray, radius: float, rgb: tuple[int, int, int]) -> None:
    """Paint every pixel whose ray lies inside the sphere's cone (an exact, aliased rendering)."""
    v, u = np.mgrid[0:INTRINSICS.height_px, 0:INTRINSICS.width_px]
    rays = INTRINSICS.rays_in_camera(np.column_stack((u.ravel(), v.ravel())))
    inside = rays @ (centre / np.linalg.norm(centre)) > math.sqrt(1 - (radius / np.linalg.norm(centre)) ** 2)
    image.reshape(-1, 3)[inside] = rgb


def test_ransac_ignores_an_occluding_bar_and_reports_truncation():
    image = np.full((240, 320, 3), 120, np.uint8)
    centre = np.array([-0.6, 0.3, 2.0])
    _draw_sphere(image, centre, 0.25, (240, 24, 24))
    u, v = INTRINSICS.project(centre[None])[0]
    cv2.rectangle(image, (int(u) - 40, int(v) + 8), (int(u) + 40, int(v) + 14), (40, 40, 40), -1)
    detector = MarkerDetector((MarkerIdentity(3, (0.95, 0.095, 0.095), 0.25),))
    (detection,) = detector.detect(image, INTRINSICS)
    truth = centre / np.linalg.norm(centre)
    assert detection.identity == 3
    assert np.degrees(np.arccos(detection.bearing_in_camera @ truth)) < 0.3
    assert detection.range_from_angular_radius_m == pytest.approx(np.linalg.norm(centre), rel=0.03)
    assert detection.inlier_fraction < 0.95  # the bar's edges were outliers
    assert not detection.truncated


def test_wrong_frames_are_rejected_with_clear_errors():
    detector = MarkerDetector((MarkerIdentity(1, (0.1, 0.9, 0.1), 0.1),))
    with pytest.raises(ValueError, match="uint8"):
        detector.detect(np.zeros((240, 320, 3), np.float32), INTRINSICS)
    with pytest.raises(ValueError, match="intrinsics"):
        detector.detect(np.zeros((100, 100, 3), np.uint8), INTRINSICS)
    with pytest.raises(ValueError, match="range_method"):
        DetectionParams(range_method="guess")


def test_rendered_accuracy_meets_the_acceptance_numbers():
    """Neighbours 1-6 m anywhere in the FOV: bearing median <= 0.2 deg, p95 <= 0.5; range median <= 3 %, p95 <= 8 %."""
    result = bench_perception(frames=16, params=SceneParams(seed=5))
    assert result["detected_fraction"] >= 0.95
    assert result["bearing_error_deg_median"] <= 0.2
    assert result["bearing_error_deg_p95"] <= 0.5
    assert result["range_error_rel_median"] <= 0.03
    assert result["range_error_rel_p95"] <= 0.08
    assert result["range_area_error_rel_median"] <= 0.03
    assert len(result["bands"]) == 5
