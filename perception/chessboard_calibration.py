"""Camera intrinsics and distortion from views of a chessboard (OpenCV: findChessboardCorners, cornerSubPix,
calibrateCamera)."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import cv2
import numpy as np

SUBPIX_WINDOW_PX = (5, 5)
SUBPIX_CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


@dataclass(frozen=True)
class ChessboardCalibration:
    """What calibrateCamera found: K (3x3, px), OpenCV distortion (k1, k2, p1, p2, k3), the image size, the RMS
    reprojection error in pixels, and which views had the board (by index in the input order)."""

    camera_matrix: np.ndarray
    distortion: np.ndarray
    width_px: int
    height_px: int
    reprojection_error_px: float
    views_used: tuple[int, ...]


def board_points_m(columns: int, rows: int, square_m: float) -> np.ndarray:
    """(columns * rows, 3) inner corners of the board in its own plane (z = 0), row by row, metres."""
    grid = np.mgrid[0:columns, 0:rows].T.reshape(-1, 2)
    return np.column_stack((grid * square_m, np.zeros(len(grid)))).astype(np.float32)


def find_corners(gray: np.ndarray, columns: int, rows: int) -> np.ndarray | None:
    """(columns * rows, 1, 2) sub-pixel inner corners of a chessboard in an 8-bit grey image, or None if not seen."""
    found, corners = cv2.findChessboardCorners(gray, (columns, rows),
                                               cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, SUBPIX_WINDOW_PX, (-1, -1), SUBPIX_CRITERIA)


def calibrate_chessboard(images: Iterable[np.ndarray], columns: int, rows: int, square_m: float,
                         min_views: int = 3) -> ChessboardCalibration:
    """Calibrate from (H, W, 3) RGB or (H, W) grey uint8 views of a board of columns x rows inner corners.

    ValueError naming what is wrong: sizes that differ, or fewer than `min_views` views with the board found.
    """
    if columns < 2 or rows < 2 or not square_m > 0:
        raise ValueError(f"board must be at least 2x2 inner corners with square_m > 0: got {columns}x{rows}, "
                         f"{square_m}")
    object_points, image_points, used, size = [], [], [], None
    board = board_points_m(columns, rows, square_m)
    for index, image in enumerate(images):
        gray = image if image.ndim == 2 else cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
        if size is None:
            size = (gray.shape[1], gray.shape[0])
        elif (gray.shape[1], gray.shape[0]) != size:
            raise ValueError(f"view {index} is {gray.shape[1]}x{gray.shape[0]}, the first was {size[0]}x{size[1]}")
        corners = find_corners(gray, columns, rows)
        if corners is not None:
            object_points.append(board)
            image_points.append(corners)
            used.append(index)
    if len(used) < min_views:
        raise ValueError(f"the {columns}x{rows} board was found in {len(used)} views, calibration needs >= {min_views}")
    rms, k, distortion, _, _ = cv2.calibrateCamera(object_points, image_points, size, None, None)
    return ChessboardCalibration(np.asarray(k, dtype=float), np.asarray(distortion, dtype=float).ravel(),
                                 size[0], size[1], float(rms), tuple(used))
