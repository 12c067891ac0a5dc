"""`zenflock calibrate` on rendered chessboard views of a known camera, with and without synthetic radial distortion;
calibration files in the formats people have, and one-line errors on bad ones."""

import json
import sys

import cv2
import numpy as np
import pytest

from agent.links.camera_calibration import CalibrationError, load_calibration
from deploy import cli
from perception.chessboard_calibration import find_corners
from perception.undistortion import FrameUndistorter, undistort_pixels
from sim.chessboard import ChessboardScene, render_chessboard_views

SCENE = ChessboardScene()  # 9x6 inner corners, 25 mm squares, 480x360, fovy 50 deg
K1 = -0.25  # the synthetic barrel distortion


def run_cli(monkeypatch, capsys, *args: str) -> tuple[int, str, str]:
    """`zenflock ARGS` in this process (no start-up cost): exit code, stdout, stderr."""
    monkeypatch.setattr(sys, "argv", ["zenflock", *args])
    with pytest.raises(SystemExit) as exit_info:
        cli.main()
    out = capsys.readouterr()
    return exit_info.value.code, out.out, out.err


@pytest.fixture(scope="module")
def views():
    return render_chessboard_views(SCENE, 20, np.random.default_rng(0))  # the board is found in 19


def distorted(image: np.ndarray, camera_matrix: np.ndarray, distortion: np.ndarray) -> np.ndarray:
    """What a lens with `distortion` would have recorded: each distorted pixel samples the pinhole image where its
    undistorted position falls."""
    h, w = image.shape[:2]
    grid = np.stack(np.meshgrid(np.arange(w), np.arange(h)), axis=-1).reshape(-1, 2).astype(np.float64)
    source = undistort_pixels(grid, camera_matrix, distortion).reshape(h, w, 2).astype(np.float32)
    return cv2.remap(image, source[..., 0], source[..., 1], cv2.INTER_LINEAR)


def write_views(folder, images):
    folder.mkdir()
    for k, image in enumerate(images):
        cv2.imwrite(str(folder / f"view{k:02d}.png"), cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    return folder


def bearings(pixels: np.ndarray, camera_matrix: np.ndarray) -> np.ndarray:
    rays = np.column_stack((pixels, np.ones(len(pixels)))) @ np.linalg.inv(camera_matrix).T
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


@pytest.mark.slow
def test_calibrate_recovers_the_rendered_cameras_k_within_1_percent(views, tmp_path, monkeypatch, capsys):
    folder = write_views(tmp_path / "views", views)
    code, out, err = run_cli(monkeypatch, capsys, "calibrate", str(folder), "--board", "9x6", "--square-m", "0.025",
                             "--out", str(tmp_path / "cam.yaml"))
    assert code == 0, err
    figures = json.loads(out)
    assert figures["views_with_board"] >= 15 and figures["reprojection_error_px"] < 0.5
    calibration = load_calibration(tmp_path / "cam.yaml")
    truth = SCENE.intrinsics
    for got, want in zip(np.asarray(calibration.camera_matrix)[[0, 1, 0, 1], [0, 1, 2, 2]],
                         (truth.fx_px, truth.fy_px, truth.cx_px, truth.cy_px)):
        assert abs(got / want - 1.0) < 0.01, (got, want)
    assert (calibration.width_px, calibration.height_px) == (SCENE.width_px, SCENE.height_px)


@pytest.mark.slow
def test_distorted_views_calibrate_and_undistort_to_within_0_1_deg_of_the_pinhole_truth(views, tmp_path, monkeypatch,
                                                                                       capsys):
    """Barrel distortion k1 = -0.25 on every view: calibrate from the distorted views; corners of a distorted view,
    undistorted (as points, and as the camera link does it: the frame remapped), give the bearings of the same
    corners in the pinhole render within 0.1 deg."""
    truth_k = SCENE.intrinsics.matrix
    truth_distortion = np.array([K1, 0.0, 0.0, 0.0, 0.0])
    bent = [distorted(v, truth_k, truth_distortion) for v in views]
    folder = write_views(tmp_path / "bent", bent)
    code, out, err = run_cli(monkeypatch, capsys, "calibrate", str(folder), "--board", "9x6", "--square-m", "0.025",
                             "--out", str(tmp_path / "cam.json"))
    assert code == 0, err
    assert json.loads(out)["reprojection_error_px"] < 0.5
    calibration = load_calibration(tmp_path / "cam.json")
    k, distortion = calibration.camera_matrix, calibration.distortion
    assert abs(distortion[0] / K1 - 1.0) < 0.1  # the k1 that was applied, within 10 %
    undistorter = FrameUndistorter(k, distortion, calibration.width_px, calibration.height_px)
    errors_points, errors_frames, errors_left_in = [], [], []
    for pinhole, view in zip(views[:6], bent[:6]):
        truth = find_corners(cv2.cvtColor(pinhole, cv2.COLOR_RGB2GRAY), 9, 6)
        seen = find_corners(cv2.cvtColor(view, cv2.COLOR_RGB2GRAY), 9, 6)
        remapped = find_corners(cv2.cvtColor(undistorter.apply(view), cv2.COLOR_RGB2GRAY), 9, 6)
        assert truth is not None and seen is not None and remapped is not None
        want = bearings(truth.reshape(-1, 2), truth_k)
        for got, errors in ((bearings(undistort_pixels(seen.reshape(-1, 2), k, distortion), k), errors_points),
                            (bearings(remapped.reshape(-1, 2), k), errors_frames)):
            errors += list(np.degrees(np.arccos(np.clip(np.sum(got * want, axis=1), -1.0, 1.0))))
        raw = bearings(seen.reshape(-1, 2), truth_k)  # control: the distortion left in
        errors_left_in += list(np.degrees(np.arccos(np.clip(np.sum(raw * want, axis=1), -1.0, 1.0))))
    assert max(errors_left_in) > 1.0  # the distortion is ten times the tolerance where the board is off-centre
    assert np.percentile(errors_points, 95) < 0.1 and np.percentile(errors_frames, 95) < 0.1, (
        np.percentile(errors_points, 95), np.percentile(errors_frames, 95))


ROS_CAMERA_INFO = """image_width: 640
image_height: 480
camera_name: front
camera_matrix:
  rows: 3
  cols: 3
  data: [500.0, 0.0, 319.5, 0.0, 501.0, 239.5, 0.0, 0.0, 1.0]
distortion_model: plumb_bob
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.1, 0.01, 0.0, 0.0, 0.0]
rectification_matrix:
  rows: 3
  cols: 3
  data: [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
"""

OPENCV_YAML = """%YAML:1.0
---
image_width: 320
image_height: 240
camera_matrix: !!opencv-matrix
   rows: 3
   cols: 3
   dt: d
   data: [ 300., 0., 159.5, 0., 300., 119.5, 0., 0., 1. ]
distortion_coefficients: !!opencv-matrix
   rows: 1
   cols: 5
   dt: d
   data: [ 0.05, 0., 0., 0., 0. ]
"""

OPENCV_JSON = """{"image_width": 320, "image_height": 240,
 "camera_matrix": {"type_id": "opencv-matrix", "rows": 3, "cols": 3, "dt": "d",
                   "data": [300.0, 0.0, 159.5, 0.0, 300.0, 119.5, 0.0, 0.0, 1.0]},
 "distortion_coefficients": {"type_id": "opencv-matrix", "rows": 1, "cols": 5, "dt": "d",
                             "data": [0.05, 0.0, 0.0, 0.0, 0.0]}}
"""


@pytest.mark.parametrize("name, text, fx, k1, width", [
    ("ros.yaml", ROS_CAMERA_INFO, 500.0, -0.1, 640), ("opencv.yaml", OPENCV_YAML, 300.0, 0.05, 320),
    ("opencv.json", OPENCV_JSON, 300.0, 0.05, 320)])
def test_calibration_files_in_ros_and_opencv_formats_load(tmp_path, name, text, fx, k1, width):
    (tmp_path / name).write_text(text)
    calibration = load_calibration(tmp_path / name)
    assert calibration.camera_matrix[0, 0] == fx and calibration.distortion[0] == k1 and calibration.width_px == width


@pytest.mark.parametrize("text, expected", [
    ("image_width: 320\nimage_height: 240\n", "no camera matrix"),
    ("camera_matrix: [1, 2, 3]\nimage_width: 320\nimage_height: 240\n", "camera_matrix must be 3x3"),
    (ROS_CAMERA_INFO.replace("image_height: 480\n", ""), "no image_height"),
    (ROS_CAMERA_INFO.replace("plumb_bob", "equidistant"), "distortion_model 'equidistant'"),
    (ROS_CAMERA_INFO.replace("[-0.1, 0.01, 0.0, 0.0, 0.0]", "[-0.1, 0.01, 0.0]"), "distortion_coefficients must"),
    (ROS_CAMERA_INFO.replace("500.0, 0.0, 319.5", "-500.0, 0.0, 319.5"), "is not a pinhole K"),
    ("camera_matrix: [1, 2\n", "not OpenCV FileStorage"),
])
def test_a_bad_calibration_file_is_one_line_naming_the_file_and_the_key(tmp_path, text, expected):
    path = tmp_path / "cam.yaml"
    path.write_text(text)
    with pytest.raises(CalibrationError) as error:
        load_calibration(path)
    message = str(error.value)
    assert message.startswith(str(path)) and expected in message and "\n" not in message, message


def test_calibrate_refuses_bad_input_in_one_line(tmp_path, monkeypatch, capsys):
    (tmp_path / "empty").mkdir()
    (tmp_path / "blank").mkdir()
    cv2.imwrite(str(tmp_path / "blank" / "a.png"), np.full((120, 160), 255, np.uint8))
    for args, expected in ((["calibrate", str(tmp_path / "empty"), "--square-m", "0.025", "--out", "x.yaml"],
                            "no images"),
                           (["calibrate", str(tmp_path / "blank"), "--board", "9by6", "--square-m", "0.025",
                             "--out", "x.yaml"], "--board expects"),
                           (["calibrate", str(tmp_path / "blank"), "--square-m", "0.025", "--out", "x.yaml"],
                            "board was found in 0 views")):
        code, out, err = run_cli(monkeypatch, capsys, *args)
        assert code == 2 and err.startswith("error: ") and expected in err and err.count("\n") == 1, err
