"""A camera's calibration read from the files people have: OpenCV FileStorage YAML/JSON (what cv2.calibrateCamera
users save: camera_matrix, distortion_coefficients, image_width, image_height) and ROS camera_info YAML
(camera_matrix / distortion_coefficients as {rows, cols, data}); written as OpenCV FileStorage YAML."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from control.camera_model import Intrinsics

# accepted spellings of each entry, first the one written
MATRIX_KEYS = ("camera_matrix", "cameraMatrix", "K")
DISTORTION_KEYS = ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D")
WIDTH_KEYS = ("image_width", "width")
HEIGHT_KEYS = ("image_height", "height")


class CalibrationError(ValueError):
    """A calibration file that cannot be used: the message names the file and the key."""


@dataclass(frozen=True)
class CameraCalibration:
    """Pinhole K (3x3, px), OpenCV distortion coefficients (k1, k2, p1, p2[, k3...]) and the image size."""

    camera_matrix: np.ndarray
    distortion: np.ndarray
    width_px: int
    height_px: int

    @property
    def intrinsics(self) -> Intrinsics:
        return Intrinsics.from_matrix(self.camera_matrix, self.width_px, self.height_px)


def _node(storage, keys: tuple[str, ...]):
    for key in keys:
        node = storage.getNode(key)
        if not node.empty() and not node.isNone():
            return key, node
    return None, None


def _numbers(node, key: str, path: Path) -> np.ndarray:
    """An opencv-matrix, a ROS {rows, cols, data} map, or a plain sequence of numbers."""
    if node.isMap() and not node.getNode("data").empty():
        data = node.getNode("data")
        if not data.isSeq():
            raise CalibrationError(f"{path}: {key}.data is not a list of numbers")
        try:
            matrix = node.mat()  # an opencv-matrix
        except (cv2.error, SystemError):
            matrix = None
        if matrix is not None:
            return np.asarray(matrix, dtype=float).ravel()
        return np.array([data.at(i).real() for i in range(data.size())], dtype=float)
    if node.isSeq():
        return np.array([node.at(i).real() for i in range(node.size())], dtype=float)
    matrix = node.mat()
    if matrix is None:
        raise CalibrationError(f"{path}: {key} is not a matrix or a list of numbers")
    return np.asarray(matrix, dtype=float).ravel()


def load_calibration(path: Path | str) -> CameraCalibration:
    """The calibration in `path` (OpenCV FileStorage YAML/JSON or ROS camera_info YAML); CalibrationError naming
    the file and the key on anything missing or wrong."""
    path = Path(path)
    if not path.is_file():
        raise CalibrationError(f"{path}: no such file")
    try:
        storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:
        detail = str(exc.__cause__ or exc).strip().splitlines()[-1].rpartition(" error: ")[2]
        raise CalibrationError(f"{path}: not OpenCV FileStorage YAML/JSON or ROS camera_info YAML: {detail}") from None
    try:
        if not storage.isOpened():
            raise CalibrationError(f"{path}: not OpenCV FileStorage YAML/JSON or ROS camera_info YAML")
        key, node = _node(storage, MATRIX_KEYS)
        if node is None:
            raise CalibrationError(f"{path}: no camera matrix (expected one of {', '.join(MATRIX_KEYS)})")
        k = _numbers(node, key, path)
        if k.size != 9 or not np.all(np.isfinite(k)):
            raise CalibrationError(f"{path}: {key} must be 3x3 finite numbers: got {k.size} values")
        k = k.reshape(3, 3)
        if not (k[0, 0] > 0 and k[1, 1] > 0) or not np.allclose(k[2], (0.0, 0.0, 1.0)):
            raise CalibrationError(f"{path}: {key} is not a pinhole K (fx, fy > 0, last row 0 0 1)")
        dkey, dnode = _node(storage, DISTORTION_KEYS)
        distortion = np.zeros(5) if dnode is None else _numbers(dnode, dkey, path)
        if distortion.size not in (4, 5, 8, 12, 14) or not np.all(np.isfinite(distortion)):
            raise CalibrationError(f"{path}: {dkey} must hold 4, 5, 8, 12 or 14 finite coefficients: got "
                                   f"{distortion.size}")
        model = storage.getNode("distortion_model")
        if not model.empty() and model.isString() and model.string() not in ("plumb_bob", "rational_polynomial"):
            raise CalibrationError(f"{path}: distortion_model {model.string()!r} is not plumb_bob or "
                                   "rational_polynomial (OpenCV's model)")
        size = []
        for keys in (WIDTH_KEYS, HEIGHT_KEYS):
            skey, snode = _node(storage, keys)
            if snode is None:
                raise CalibrationError(f"{path}: no {keys[0]}")
            value = snode.real()
            if not (value >= 1 and value == int(value)):
                raise CalibrationError(f"{path}: {skey} must be a whole number of pixels >= 1: got {value}")
            size.append(int(value))
    finally:
        storage.release()
    return CameraCalibration(k, distortion, size[0], size[1])


def save_calibration(path: Path | str, calibration: CameraCalibration, reprojection_error_px: float | None = None
                     ) -> None:
    """Write OpenCV FileStorage (YAML, or JSON for a .json path) that load_calibration and OpenCV read back."""
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    try:
        storage.write("image_width", int(calibration.width_px))
        storage.write("image_height", int(calibration.height_px))
        storage.write("camera_matrix", np.asarray(calibration.camera_matrix, dtype=float))
        storage.write("distortion_coefficients", np.asarray(calibration.distortion, dtype=float).reshape(1, -1))
        if reprojection_error_px is not None:
            storage.write("avg_reprojection_error", float(reprojection_error_px))
    finally:
        storage.release()
