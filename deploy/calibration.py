"""`zenflock calibrate IMAGES_DIR`: chessboard calibration of a camera from a folder of views, written as OpenCV
FileStorage YAML (what `zenflock agent --calibration` and OpenCV read)."""

from __future__ import annotations

import re
from pathlib import Path

import cv2

from agent.links.camera_calibration import CameraCalibration, save_calibration
from deploy.user_errors import UsageError
from perception.chessboard_calibration import calibrate_chessboard

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff")


def parse_board(text: str) -> tuple[int, int]:
    """'9x6' -> (9, 6) inner corners (columns x rows)."""
    match = re.fullmatch(r"\s*(\d+)\s*[xX]\s*(\d+)\s*", text)
    if not match or min(int(match[1]), int(match[2])) < 2:
        raise UsageError(f"--board expects COLUMNSxROWS inner corners, each >= 2 (e.g. 9x6): got {text!r}")
    return int(match[1]), int(match[2])


def calibrate_folder(images_dir: Path, board: str, square_m: float, out: Path) -> dict:
    """Calibrate from every image in `images_dir` (sorted by name), write `out`, return the figures."""
    columns, rows = parse_board(board)
    if not square_m > 0:
        raise UsageError(f"--square-m must be > 0: got {square_m}")
    if not images_dir.is_dir():
        raise UsageError(f"{images_dir}: not a folder of images")
    paths = sorted(p for p in images_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise UsageError(f"{images_dir}: no images ({', '.join(IMAGE_SUFFIXES)})")
    images = []
    for path in paths:
        image = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if image is None:
            raise UsageError(f"{path}: not an image OpenCV can read")
        images.append(image)
    try:
        result = calibrate_chessboard(images, columns, rows, square_m)
    except ValueError as exc:
        raise UsageError(f"{images_dir}: {exc}") from None
    calibration = CameraCalibration(result.camera_matrix, result.distortion, result.width_px, result.height_px)
    try:
        save_calibration(out, calibration, result.reprojection_error_px)
    except (cv2.error, SystemError, OSError) as exc:
        raise UsageError(f"--out {out}: cannot write there: {exc}") from None
    k = result.camera_matrix
    return {"views": len(paths), "views_with_board": len(result.views_used),
            "reprojection_error_px": result.reprojection_error_px, "fx_px": float(k[0, 0]), "fy_px": float(k[1, 1]),
            "cx_px": float(k[0, 2]), "cy_px": float(k[1, 2]),
            "distortion": [float(v) for v in result.distortion], "out": str(out)}
