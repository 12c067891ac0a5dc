"""`zenflock check` in vision mode: graph edges the cameras cannot observe in the desired formation are named."""

import pytest

from deploy.metrics.camera_coverage import camera_coverage_warnings, smallest_covering_arc_deg
from deploy.check import check_scenario
from deploy.scenario import load_scenario
from tests.deploy.conftest import SCENARIOS


def _check(path, **overrides) -> list[str]:
    lines = []
    check_scenario(load_scenario(path, overrides), echo=lines.append)
    return lines


def test_covering_arc_wraps_around_north():
    assert smallest_covering_arc_deg([350.0, 10.0]) == pytest.approx((20.0, 0.0))
    assert smallest_covering_arc_deg([0.0, 90.0, 180.0])[0] == pytest.approx(180.0)
    assert smallest_covering_arc_deg([45.0]) == (0.0, 45.0)


def test_vision7_sees_every_edge_but_a_complete_heptagon_does_not_fit_one_camera():
    assert not any("warning" in line for line in _check(SCENARIOS / "vision7.toml"))
    lines = _check(SCENARIOS / "vision7.toml", **{"graph.edges": "complete"})
    warnings = [line for line in lines if "unobservable edge" in line]
    # from a heptagon vertex the other six span 128.6 deg: more than the 100 deg camera
    assert len(warnings) == 7 and "span 129 deg" in warnings[0]


def test_cameras_around_the_body_cover_what_one_cannot():
    assert not any("warning" in line for line in
                   _check(SCENARIOS / "vision7.toml", **{"graph.edges": "complete", "sensing.cameras": 4}))
    # three 60 deg cameras leave 60 deg gaps: some neighbours fall in them
    lines = _check(SCENARIOS / "vision7.toml", **{"graph.edges": "complete", "sensing.cameras": 3,
                                                   "sensing.fov_deg": 60.0})
    assert any("falls between the 3 cameras' views" in line for line in lines)


def test_far_markers_and_steep_elevations_are_flagged():
    far = _check(SCENARIOS / "vision7.toml", **{"formation.scale_m": 40.0})
    assert any("too small to detect" in line for line in far)
    desired = [[0.0, 0.0, 0.0], [1.0, 0.0, 3.0]]
    warnings = camera_coverage_warnings(desired, [[1], [0]], dimension=3, cameras=1, hfov_deg=100.0,
                                        vfov_deg=84.0, focal_px=134.0, marker_radius_m=0.15, yaws_rad=())
    assert len(warnings) == 2 and "elevation" in warnings[0]
