"""One ENU frame for a swarm of autopilots: each autopilot's local NED origin is its own, HOME_POSITION places it.

Flat-earth (tangent plane) geometry: exact enough over a field (the error grows as distance² / Earth radius, about
1 mm at 100 m), and the inverse of what the simulated endpoints use to report latitude and longitude.
"""

from __future__ import annotations

import math

import numpy as np

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius


def enu_from_geodetic(point: tuple[float, float, float], origin: tuple[float, float, float]) -> np.ndarray:
    """(lat deg, lon deg, alt m) -> east, north, up in metres from `origin` (lat deg, lon deg, alt m)."""
    lat, lon, alt = point
    lat0, lon0, alt0 = origin
    north = math.radians(lat - lat0) * EARTH_RADIUS_M
    east = math.radians(lon - lon0) * EARTH_RADIUS_M * math.cos(math.radians(lat0))
    return np.array([east, north, alt - alt0])


def geodetic_from_enu(enu_m, origin: tuple[float, float, float]) -> tuple[float, float, float]:
    """East, north, up in metres from `origin` -> (lat deg, lon deg, alt m): the inverse of `enu_from_geodetic`."""
    east, north, up = (float(v) for v in enu_m)
    lat0, lon0, alt0 = origin
    lat = lat0 + math.degrees(north / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(east / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 + up


def local_origin_in_swarm_enu(home: tuple[float, float, float], home_local_enu: np.ndarray,
                              swarm_origin: tuple[float, float, float]) -> np.ndarray:
    """Where an autopilot's local origin lies in the swarm frame: its home (HOME_POSITION, geodetic and local)."""
    return enu_from_geodetic(home, swarm_origin) - np.asarray(home_local_enu, dtype=float)
