"""Dataset writer: 200 frames round-trip (KITTI 3-D boxes re-projected give the YOLO boxes within 2 px) and match pixels."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import json

import cv2
import numpy as np
import pytest

from deploy.dataset import kitti_sphere_from_label, sphere_bbox_px, write_dataset

SCENARIO = """name = "vision_dataset"
seed = 4
[agents]
count = 4
vehicle = "point"
"""


@pytest.mark.slow
def test_200_frames_round_trip(tmp_path):
    scenario = tmp_path / "scenario.toml"
    scenario.write_text(SCENARIO)
    summary = write_dataset(scenario, 200, tmp_path / "out")
    out = tmp_path / "out"
    assert summary["frames"] == 200 and summary["boxes"] > 200
    meta = json.loads((out / "dataset.json").read_text())
    k = np.array(meta["camera"]["K"])
    width, height = meta["camera"]["width_px"], meta["camera"]["height_px"]
    calib = (out / "kitti" / "calib" / "000000.txt").read_text().split()
    assert np.array(calib[1:], dtype=float).reshape(3, 4)[:, :3] == __import__("pytest").approx(k)
    worst = 0.0
    checked_pixels = 0
    agreeing = 0  # labels are exact; a few markers are partly hidden behind another robot's body, which is unlabelled
    for index in range(200):
        name = f"{index:06d}"
        yolo = [line.split() for line in (out / "labels" / f"{name}.txt").read_text().splitlines()]
        kitti = [line.split() for line in (out / "kitti" / "label_2" / f"{name}.txt").read_text().splitlines()]
        assert len(yolo) == len(kitti)
        image = cv2.cvtColor(cv2.imread(str(out / "images" / f"{name}.png")), cv2.COLOR_BGR2HSV)
        for y_fields, k_fields in zip(yolo, kitti):
            assert len(k_fields) == 15 and k_fields[0] == f"Robot{y_fields[0]}"
            cx, cy, w, h = (float(v) for v in y_fields[1:])
            yolo_box = np.array([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2]) * [width, height, width, height] - 0.5
            centre, radius = kitti_sphere_from_label(k_fields)
            x0, y0, x1, y1 = sphere_bbox_px(centre, radius, k)
            projected = np.array([max(x0, -0.5), max(y0, -0.5), min(x1, width - 0.5), min(y1, height - 0.5)])
            worst = max(worst, float(np.abs(projected - yolo_box).max()))
            kitti_box = np.array(k_fields[4:8], dtype=float)
            assert np.abs(kitti_box - yolo_box).max() < 0.01
            # Where the marker is fully visible and not overlapped, its coloured pixels fill the box to within 2 px.
            if float(k_fields[1]) == 0.0 and w * width > 6:
                hue = int(round(float(y_fields[0]) * 180 / 4)) % 180
                mask = (np.abs(((image[:, :, 0].astype(int) - hue + 90) % 180) - 90) <= 6) & (image[:, :, 1] > 200)
                window = mask[max(int(yolo_box[1]) - 3, 0):int(yolo_box[3]) + 4, max(int(yolo_box[0]) - 3, 0):int(yolo_box[2]) + 4]
                rows, cols = np.nonzero(window)
                if len(rows) and not any(other is not y_fields and _overlap(other, y_fields) for other in yolo):
                    col0 = max(int(yolo_box[0]) - 3, 0)
                    checked_pixels += 1
                    agreeing += abs(cols.min() + col0 - yolo_box[0]) < 2.0 and abs(cols.max() + col0 - yolo_box[2]) < 2.0
    assert worst < 2.0
    assert checked_pixels > 50 and agreeing >= 0.9 * checked_pixels


def _overlap(a, b) -> bool:
    ax, ay, aw, ah = (float(v) for v in a[1:])
    bx, by, bw, bh = (float(v) for v in b[1:])
    return abs(ax - bx) < (aw + bw) / 2 + 0.02 and abs(ay - by) < (ah + bh) / 2 + 0.02
