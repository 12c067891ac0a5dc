"""The checks every receive path of an agent makes beyond the schema (finite and bounded values are the schema's:
transport.messages.Real): unit quaternions, unit vectors, rotations. Each raises RejectedMessage naming the field."""

from __future__ import annotations

import math
from collections.abc import Iterable

import numpy as np

from transport.messages import RejectedMessage

QUATERNION_NORM_TOLERANCE = 0.5  # a norm within 0.5 of 1 is a unit quaternion off by rounding; it is normalised
ORTHONORMAL_TOLERANCE = 1e-3


def check_unit_quaternion(q: Iterable[float], field: str) -> None:
    """q = (w, x, y, z) must have a norm near 1 (it is normalised where it is used)."""
    w, x, y, z = q
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    if not abs(norm - 1.0) < QUATERNION_NORM_TOLERANCE:
        raise RejectedMessage(f"{field}: norm {norm:.3g} is not ~1")


def check_unit_vectors(vectors: Iterable[Iterable[float]], field: str, *, tolerance: float) -> None:
    """Every (x, y, z) of `vectors` must have a norm within `tolerance` of 1 (one call per message: a receive path
    checks every bearing of every share at every tick)."""
    low, high = (1.0 - tolerance) ** 2 if tolerance < 1.0 else 0.0, (1.0 + tolerance) ** 2
    for x, y, z in vectors:
        squared = x * x + y * y + z * z
        if not low <= squared <= high:  # NaN fails too
            raise RejectedMessage(f"{field}: norm {math.sqrt(squared):.3g} is not ~1")


def check_rotation(rows: Iterable[float], field: str) -> None:
    """Nine row-major values must form an orthonormal 3x3 matrix."""
    r = np.asarray(rows, dtype=float).reshape(3, 3)
    if not np.allclose(r @ r.T, np.eye(3), atol=ORTHONORMAL_TOLERANCE):
        raise RejectedMessage(f"{field}: not a rotation")


def rotation_from_wxyz(q: tuple[float, float, float, float], field: str = "quaternion_wxyz") -> np.ndarray:
    """Unit quaternion (w, x, y, z) -> 3x3 rotation matrix body -> world (checked, then normalised).

    Written out rather than through scipy's Rotation: importing scipy.spatial costs an agent process
    ~0.2 s of start-up and ~25 MB of memory for one conversion.
    """
    check_unit_quaternion(q, field)
    w, x, y, z = q
    norm = (w * w + x * x + y * y + z * z) ** 0.5
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return np.array([
        [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
        [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
        [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
    ])


def quaternion_wxyz(rotation: np.ndarray) -> tuple[float, float, float, float]:
    """A rotation matrix as a unit quaternion (w, x, y, z), w >= 0 (Shepperd's method): rotation_from_wxyz's inverse,
    written out for the same reason."""
    r = np.asarray(rotation, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s)
    elif r[0, 0] > r[1, 1] and r[0, 0] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = ((r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s)
    elif r[1, 1] > r[2, 2]:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = ((r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = ((r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s)
    sign = -1.0 if q[0] < 0 else 1.0
    return tuple(float(sign * v) for v in q)
