"""Marker detection: eq. 35 iteration count, five-point conics, RANSAC, the sphere cone (plain vs batched refinement), accuracy."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import math

import cv2
import numpy as np
import pytest

from deploy.bench.perception import SceneParams, bench_perception
from deploy.dataset import sphere_bbox_px
from control.camera_model import Intrinsics
from perception.ellipse_fit import conics_through_five_points, draw_samples, ellipse_to_conic, ransac_ellipse
from perception.marker_detection import (DetectionParams, MarkerDetector, MarkerIdentity, ransac_iterations,
                                         sphere_cone_from_conic)
from perception.sphere_cone import refine_sphere_cone, refine_sphere_cones, tangent_basis

INTRINSICS = Intrinsics.from_vertical_fov(90.0, 320, 240)


def test_ransac_iterations_follow_eq_35():
    assert ransac_iterations(0.99, 0.5, 5) == pytest.approx(math.log(0.01) / math.log(1 - 0.5**5))
    assert ransac_iterations(0.99, 0.0) == 0.0
    assert ransac_iterations(0.99, 1.0) == math.inf


def _ellipse_points(centre, axes, angle_deg, count):
    t = np.linspace(0.0, 2.0 * math.pi, count, endpoint=False)
    c, s = math.cos(math.radians(angle_deg)), math.sin(math.radians(angle_deg))
    x, y = 0.5 * axes[0] * np.cos(t), 0.5 * axes[1] * np.sin(t)
    return np.column_stack((centre[0] + c * x - s * y, centre[1] + s * x + c * y))


def _unit(conic):
    flat = np.asarray(conic, dtype=float).ravel()
    return flat / np.linalg.norm(flat) * np.sign(flat[0])


def test_five_point_conics_match_the_ellipse_including_one_through_the_origin():
    ellipses = [((3.0, -1.0), (4.0, 2.0), 30.0), ((2.0, 0.0), (4.0, 3.0), 0.0)]  # the second passes through (0, 0)
    samples = np.array([_ellipse_points(*e, 5) for e in ellipses])
    for (centre, axes, angle), (a, b, c, d, e, f) in zip(ellipses, conics_through_five_points(samples)):
        q = np.array([[a, b / 2, d / 2], [b / 2, c, e / 2], [d / 2, e / 2, f]])
        assert np.allclose(_unit(q), _unit(ellipse_to_conic(centre, axes, angle)), atol=1e-9)


def test_draw_samples_never_repeats_a_point():
    samples = draw_samples(np.random.default_rng(1), 6, 500)
    assert samples.shape == (500, 5) and (np.diff(np.sort(samples, axis=1), axis=1) > 0).all()


def test_ransac_ellipse_ignores_a_straight_occluding_edge():
    rng = np.random.default_rng(3)
    ellipse = ((160.0, 120.0), (40.0, 30.0), 20.0)
    on_ellipse = _ellipse_points(*ellipse, 120) + rng.normal(0.0, 0.1, (120, 2))
    occluder = np.column_stack((np.linspace(140.0, 180.0, 50), np.full(50, 128.0)))
    fit = ransac_ellipse(np.concatenate((on_ellipse, occluder)), rng, success_probability=0.99,
                         inlier_threshold_px=0.6, max_iterations=60, early_exit_inlier_fraction=0.95)
    (cx, cy), axes, _, = fit[0]
    inliers, iterations = fit[1], fit[2]
    assert math.hypot(cx - 160.0, cy - 120.0) < 0.2 and np.allclose(sorted(axes), [30.0, 40.0], atol=0.3)
    assert inliers[:120].mean() > 0.9 and inliers[120:].mean() < 0.2
    assert 1 < iterations <= 60


def _reference_refine_sphere_cone(rays, axis, alpha_rad, iterations):
    """The plain Gauss-Newton loop with an explicit (M, 3) Jacobian, as the detector first had it."""
    a = axis / np.linalg.norm(axis)
    alpha = float(alpha_rad)
    jacobian = np.empty((len(rays), 3))
    jacobian[:, 2] = -1.0
    for _ in range(iterations):
        e1, e2 = tangent_basis(a)
        projections = rays @ np.column_stack((a, e1, e2))
        angles = np.arccos(np.clip(projections[:, 0], -1.0, 1.0))
        sines = np.maximum(np.sin(angles), 1e-9)
        jacobian[:, 0] = -projections[:, 1] / sines
        jacobian[:, 1] = -projections[:, 2] / sines
        step = np.linalg.solve(jacobian.T @ jacobian, -(jacobian.T @ (angles - alpha)))
        a = a + step[0] * e1 + step[1] * e2
        a /= np.linalg.norm(a)
        alpha += float(step[2])
        if abs(step).max() < 1e-6:
            break
    return a, alpha


def _noisy_cone_rays(rng, axis, alpha, count, noise_rad):
    axis = axis / np.linalg.norm(axis)
    e1, e2 = tangent_basis(axis)
    phi = rng.uniform(0.0, 2.0 * math.pi, count)
    theta = alpha + rng.normal(0.0, noise_rad, count)
    rays = np.cos(theta)[:, None] * axis + np.sin(theta)[:, None] * (np.cos(phi)[:, None] * e1 + np.sin(phi)[:, None] * e2)
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def test_batched_cone_refinement_matches_the_plain_loop():
    rng = np.random.default_rng(4)
    cones = [(np.array([0.3, -0.2, 1.0]), 0.05, 40), (np.array([-0.8, 0.5, 1.0]), 0.02, 25), (np.array([0.0, 0.0, 1.0]), 0.12, 200)]
    ray_sets = [_noisy_cone_rays(rng, a, alpha, n, 2e-3) for a, alpha, n in cones]
    starts_axes = [(a + rng.normal(0.0, 0.01, 3), alpha * 1.05) for a, alpha, _ in cones]
    starts = np.cumsum([0] + [len(r) for r in ray_sets[:-1]])
    axes, alphas = refine_sphere_cones(np.concatenate(ray_sets), starts, np.array([a for a, _ in starts_axes]),
                                       np.array([alpha for _, alpha in starts_axes]), 3, tolerance=0.0)
    for k, (rays, (axis0, alpha0)) in enumerate(zip(ray_sets, starts_axes)):
        reference_axis, reference_alpha = _reference_refine_sphere_cone(rays, axis0, alpha0, 3)
        assert np.linalg.norm(axes[k] - reference_axis) < 1e-9 and abs(alphas[k] - reference_alpha) < 1e-9
        single_axis, single_alpha = refine_sphere_cone(rays, axis0, alpha0, 3)
        assert np.degrees(np.arccos(min(1.0, single_axis @ reference_axis))) < 1e-4 and abs(single_alpha - reference_alpha) < 1e-7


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


def test_small_far_markers_survive_the_coarse_candidate_stage():
    """Six markers of the 7-colour hue wheel at 6 m (about 3 px radius) near the corners and centre are all found."""
    image = np.full((240, 320, 3), 120, np.uint8)
    identities, centres = [], {}
    for i, (u, v) in enumerate([(20, 20), (300, 25), (160, 120), (30, 215), (295, 218), (100, 60)]):
        hue_deg = 360.0 * i / 7.0
        rgb = cv2.cvtColor(np.array([[[hue_deg, 0.9, 0.9]]], np.float32), cv2.COLOR_HSV2RGB)[0, 0]
        ray = INTRINSICS.rays_in_camera([[u, v]])[0]
        centres[i] = 6.0 * ray
        _draw_sphere(image, centres[i], 0.15, tuple(int(round(255 * c)) for c in rgb))
        identities.append(MarkerIdentity(i, tuple(float(c) for c in rgb), 0.15))
    detections = {d.identity: d for d in MarkerDetector(tuple(identities)).detect(image, INTRINSICS)}
    assert sorted(detections) == list(range(6))
    for i, detection in detections.items():
        truth = centres[i] / np.linalg.norm(centres[i])
        assert np.degrees(np.arccos(min(1.0, detection.bearing_in_camera @ truth))) < 0.5
        assert detection.range_from_angular_radius_m == pytest.approx(6.0, rel=0.15)


def test_wrong_frames_are_rejected_with_clear_errors():
    detector = MarkerDetector((MarkerIdentity(1, (0.1, 0.9, 0.1), 0.1),))
    with pytest.raises(ValueError, match="uint8"):
        detector.detect(np.zeros((240, 320, 3), np.float32), INTRINSICS)
    with pytest.raises(ValueError, match="intrinsics"):
        detector.detect(np.zeros((100, 100, 3), np.uint8), INTRINSICS)
    with pytest.raises(ValueError, match="range_method"):
        DetectionParams(range_method="guess")


@pytest.mark.slow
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
