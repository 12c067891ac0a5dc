"""Marker colours in a frame: hue lookup table, per-pixel labels, and candidate blob windows found on a coarse grid."""

from __future__ import annotations

import math
from typing import Iterator

import cv2
import numpy as np

COARSE_STRIDE_PX = 2  # candidate blobs are found on every 2nd pixel of every 2nd row, then fitted at full resolution
ROI_MARGIN_PX = 2 * COARSE_STRIDE_PX  # full-resolution pixels added around a candidate's coarse bounding box


def hue_lut(hues_deg: tuple[float, ...], tolerance_deg: float) -> np.ndarray:
    """(256,) uint8 label (index + 1, 0 = none) per OpenCV 8-bit hue (0..179, 2 degrees per step): the nearest hue."""
    lut = np.zeros(256, dtype=np.uint8)
    wheel_deg = np.arange(256) * 2.0
    best = np.full(256, np.inf)
    for index, hue in enumerate(hues_deg):
        difference = np.abs((wheel_deg - hue + 180.0) % 360.0 - 180.0)
        take = (difference <= tolerance_deg) & (difference < best)
        lut[take] = index + 1
        best[take] = difference[take]
    lut[180:] = 0
    return lut


class ColourBlobs:
    """Labels pixels by marker colour and finds the windows worth fitting; holds its lookup table between frames."""

    def __init__(self, hues_deg: tuple[float, ...], tolerance_deg: float, min_saturation: float, min_value: float) -> None:
        if len(hues_deg) > 254:
            raise ValueError(f"at most 254 identities: got {len(hues_deg)}")
        self.colours = len(hues_deg)
        self._lut = hue_lut(hues_deg, tolerance_deg)
        self._hsv_low = (0, int(math.ceil(min_saturation * 255)), int(math.ceil(min_value * 255)))
        self._dilation = np.ones((3, 3), np.uint8)

    def labels(self, image: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 RGB -> (h, w) uint8 colour label per pixel (index + 1, 0 = no marker colour)."""
        hsv = cv2.cvtColor(image, cv2.COLOR_RGB2HSV)
        saturated = cv2.inRange(hsv, self._hsv_low, (255, 255, 255))
        return cv2.bitwise_and(cv2.LUT(hsv[:, :, 0], self._lut), saturated)

    def windows(self, frame: np.ndarray, min_area_px: int) -> Iterator[tuple[np.ndarray, tuple[int, int], int]]:
        """Yield (mask (h, w) uint8 0/1, window origin (x0, y0) px, colour index) per colour of each candidate blob.

        One threshold of the frame subsampled by COARSE_STRIDE_PX finds the candidates (connected outlines of the
        dilated mask, so a blob is not split between samples); each is thresholded again at full resolution inside its
        own window, only for the colours it contains, and kept when it has min_area_px pixels of that colour.
        """
        stride, (height, width) = COARSE_STRIDE_PX, frame.shape[:2]
        # INTER_NEAREST at scale 1/2 keeps pixel (2i, 2j): frame[::2, ::2] without numpy's slow strided copy.
        coarse_size = ((width + stride - 1) // stride, (height + stride - 1) // stride)
        coarse_labels = self.labels(cv2.resize(frame, coarse_size, interpolation=cv2.INTER_NEAREST))
        candidates = cv2.dilate((coarse_labels > 0).view(np.uint8), self._dilation)
        outlines, _ = cv2.findContours(candidates, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
        if not outlines:
            return
        # Component ids tell a candidate's own colours from a neighbour's reaching into its box (cheaper than stats).
        _, components = cv2.connectedComponents(candidates, connectivity=8)
        for outline in outlines:
            x, y, w, h = cv2.boundingRect(outline)
            own = components[y : y + h, x : x + w] == components[outline[0, 0, 1], outline[0, 0, 0]]
            present = np.bincount(coarse_labels[y : y + h, x : x + w][own], minlength=self.colours + 1)
            colours = np.nonzero(present[1:])[0] + 1
            if len(colours) == 0:
                continue
            x0, y0 = max(stride * x - ROI_MARGIN_PX, 0), max(stride * y - ROI_MARGIN_PX, 0)
            x1, y1 = min(stride * (x + w) + ROI_MARGIN_PX, width), min(stride * (y + h) + ROI_MARGIN_PX, height)
            window_labels = self.labels(frame[y0:y1, x0:x1])
            for label in colours:
                mask = (window_labels == label).view(np.uint8)
                if cv2.countNonZero(mask) >= min_area_px:
                    yield mask, (int(x0), int(y0)), int(label - 1)
