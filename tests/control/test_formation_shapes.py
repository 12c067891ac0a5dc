"""Tests for control.formation_shapes."""

import numpy as np
import pytest

from control.formation_shapes import formation_points


def test_polygon_2d_has_circumradius_and_zero_z():
    points = formation_points("polygon", 7, 2, 2.5)
    assert points.shape == (7, 3)
    np.testing.assert_allclose(np.linalg.norm(points[:, :2], axis=1), 2.5)
    np.testing.assert_allclose(points[:, 2], 0.0)
    np.testing.assert_allclose(points.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(points[0], [2.5, 0.0, 0.0])


def test_polygon_3d_is_a_crown():
    points = formation_points("polygon", 6, 3, 2.0)
    np.testing.assert_allclose(points[:, 2], [0.6, -0.6, 0.6, -0.6, 0.6, -0.6])
    np.testing.assert_allclose(np.linalg.norm(points[:, :2], axis=1), 2.0)


def test_line_is_centred_and_spaced():
    points = formation_points("line", 4, 3, 1.5)
    np.testing.assert_allclose(points[:, 0], [-2.25, -0.75, 0.75, 2.25])
    np.testing.assert_allclose(points[:, 1:], 0.0)


def test_points_2d_rows_get_zero_z_and_3d_rows_kept():
    np.testing.assert_allclose(formation_points("points", 2, 2, 1.0, [[0, 0], [1, 2]]), [[0, 0, 0], [1, 2, 0]])
    np.testing.assert_allclose(formation_points("points", 2, 3, 1.0, [[0, 0, 1], [1, 2, 3]]), [[0, 0, 1], [1, 2, 3]])


@pytest.mark.parametrize(
    "args, message",
    [
        (("hexagon", 3, 2, 1.0), "shape must be one of"),
        (("polygon", 0, 2, 1.0), "count must be"),
        (("polygon", 3, 4, 1.0), "dimension must be 2 or 3"),
        (("polygon", 3, 2, -1.0), "scale_m must be > 0"),
        (("points", 3, 2, 1.0, [[0, 0], [1, 1]]), "count is 3"),
        (("points", 2, 2, 1.0, None), "needs a points list"),
        (("points", 2, 2, 1.0, [[0, 0, 1], [1, 1, 0]]), "non-zero z"),
        (("points", 2, 2, 1.0, [[0, 0], [0, 0]]), "coincide"),
        (("points", 2, 2, 1.0, [[0], [1]]), "rows of"),
    ],
)
def test_bad_input_raises_clear_error(args, message):
    with pytest.raises(ValueError, match=message):
        formation_points(*args)
