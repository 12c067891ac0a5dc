"""Which graph edges the cameras can observe in the desired formation (`zenflock check` in vision mode)."""

from __future__ import annotations

import math

import numpy as np

from control.so3 import wrap_angle

MIN_MARKER_RADIUS_PX = 1.5  # below this a marker is a few pixels: detection and its bearing fall apart


def _wrap_deg(angle_deg: float) -> float:
    return math.degrees(float(wrap_angle(math.radians(angle_deg))))


def smallest_covering_arc_deg(angles_deg: list[float]) -> tuple[float, float]:
    """(width, centre) of the smallest circular arc holding every angle (degrees): 360 minus the largest gap."""
    if not angles_deg:
        return 0.0, 0.0
    a = sorted(x % 360.0 for x in angles_deg)
    gaps = [(a[(k + 1) % len(a)] - a[k]) % 360.0 for k in range(len(a))]
    if len(a) == 1:
        return 0.0, a[0]
    k = int(np.argmax(gaps))
    start = a[(k + 1) % len(a)]
    width = 360.0 - gaps[k]
    return width, _wrap_deg(start + width / 2.0)


def camera_coverage_warnings(desired_m: np.ndarray, neighbours: list[list[int]], *, dimension: int,
                             cameras: int, hfov_deg: float, vfov_deg: float, focal_px: float,
                             marker_radius_m: float, yaws_rad: tuple[float, ...]) -> list[str]:
    """Warnings, one per agent, for graph edges no camera can see once the formation is reached.

    One camera is centre-steered: every neighbour must fit in its horizontal field of view at once (with the marker's
    own angular size as margin). Several cameras keep the body's initial yaw: each neighbour's desired direction must
    fall inside one camera's view. In 3-D the elevation must fit the vertical field of view. A marker smaller than
    MIN_MARKER_RADIUS_PX at the desired distance is flagged too (the formation's scale is only a target for the
    bearing-only law).
    """
    warnings = []
    for i, nbrs in enumerate(neighbours):
        unseen: list[str] = []
        azimuths = {}
        for j in nbrs:
            delta = np.asarray(desired_m[j], dtype=float) - np.asarray(desired_m[i], dtype=float)
            distance = float(np.linalg.norm(delta))
            margin = math.degrees(math.asin(min(1.0, marker_radius_m / max(distance, 1e-9))))
            azimuths[j] = (math.degrees(math.atan2(delta[1], delta[0])), margin)
            if dimension == 3:
                elevation = math.degrees(math.asin(max(-1.0, min(1.0, delta[2] / max(distance, 1e-9)))))
                if abs(elevation) + margin > vfov_deg / 2.0:
                    unseen.append(f"({i}, {j}) at {elevation:.0f} deg elevation, outside the {vfov_deg:.0f} deg "
                                  f"vertical view")
            radius_px = focal_px * marker_radius_m / max(distance, 1e-9)
            if radius_px < MIN_MARKER_RADIUS_PX:
                unseen.append(f"({i}, {j}) at {distance:.1f} m: the marker would be {radius_px:.1f} px across "
                              f"(radius), too small to detect")
        if cameras == 1 and azimuths:
            width, _ = smallest_covering_arc_deg([a for a, _ in azimuths.values()])
            margin = max(m for _, m in azimuths.values())
            if width + 2 * margin > hfov_deg:
                unseen.append(f"neighbours {sorted(azimuths)} span {width:.0f} deg (+{2 * margin:.0f} deg of "
                              f"marker) but one forward camera sees {hfov_deg:.0f} deg: they cannot all be in view")
        elif azimuths:
            yaw = math.degrees(yaws_rad[i]) if yaws_rad else 0.0
            for j, (azimuth, margin) in azimuths.items():
                offsets = [abs(_wrap_deg(azimuth - yaw - 360.0 * k / cameras)) for k in range(cameras)]
                if min(offsets) + margin > hfov_deg / 2.0:
                    unseen.append(f"({i}, {j}) at azimuth {_wrap_deg(azimuth - yaw):.0f} deg falls between the "
                                  f"{cameras} cameras' views")
        if unseen:
            warnings.append(f"agent {i}: unobservable edge: " + "; ".join(unseen))
    return warnings
