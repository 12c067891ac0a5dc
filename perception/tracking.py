"""IoU tracking of marker detections with persistent track IDs; identity from colour (IBVR seed, perception pipeline)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from perception.marker_detection import MarkerDetection

MAX_MISSED_FRAMES = 3  # IBVR: a track without a match for three consecutive frames is deleted


def box_iou(a: tuple[float, float, float, float], b: tuple[float, float, float, float]) -> float:
    """Intersection over union of two (x0, y0, x1, y1) pixel boxes (x1, y1 exclusive)."""
    width = min(a[2], b[2]) - max(a[0], b[0])
    height = min(a[3], b[3]) - max(a[1], b[1])
    if width <= 0 or height <= 0:
        return 0.0
    intersection = width * height
    union = (a[2] - a[0]) * (a[3] - a[1]) + (b[2] - b[0]) * (b[3] - b[1]) - intersection
    return float(intersection / union) if union > 0 else 0.0


@dataclass
class Track:
    """A tracked marker: persistent id, colour identity, last box and detection, and consecutive missed frames."""

    track_id: int
    identity: int
    bbox_px: tuple[int, int, int, int]
    detection: MarkerDetection
    age_frames: int = 1
    missed_frames: int = 0


@dataclass(frozen=True)
class TrackerParams:
    min_iou: float = 0.1
    max_missed_frames: int = MAX_MISSED_FRAMES
    require_same_identity: bool = True

    def __post_init__(self) -> None:
        if not 0.0 <= self.min_iou < 1.0:
            raise ValueError(f"min_iou must be in [0, 1): got {self.min_iou}")
        if self.max_missed_frames < 1:
            raise ValueError(f"max_missed_frames must be >= 1: got {self.max_missed_frames}")


@dataclass
class IouTracker:
    """Links detections frame to frame by box overlap (greedy, highest IoU first) among detections of one colour.

    Unmatched detections start new tracks; a track unmatched for more than max_missed_frames frames in a row is
    deleted (IBVR: deleted after three missed frames), so a re-appearing marker gets a new track id.
    """

    params: TrackerParams = field(default_factory=TrackerParams)
    tracks: list[Track] = field(default_factory=list)
    _next_id: int = 0

    def update(self, detections: list[MarkerDetection]) -> list[Track]:
        """Associate this frame's detections; returns the tracks matched or created in this frame."""
        pairs = []
        for t, track in enumerate(self.tracks):
            for d, detection in enumerate(detections):
                if self.params.require_same_identity and detection.identity != track.identity:
                    continue
                iou = box_iou(track.bbox_px, detection.bbox_px)
                if iou >= self.params.min_iou:
                    pairs.append((iou, t, d))
        pairs.sort(reverse=True)
        used_tracks: set[int] = set()
        used_detections: set[int] = set()
        current: list[Track] = []
        for _, t, d in pairs:
            if t in used_tracks or d in used_detections:
                continue
            used_tracks.add(t)
            used_detections.add(d)
            track = self.tracks[t]
            track.bbox_px = detections[d].bbox_px
            track.detection = detections[d]
            track.age_frames += 1
            track.missed_frames = 0
            current.append(track)
        survivors = []
        for t, track in enumerate(self.tracks):
            if t not in used_tracks:
                track.missed_frames += 1
            if track.missed_frames < self.params.max_missed_frames:
                survivors.append(track)
        for d, detection in enumerate(detections):
            if d not in used_detections:
                track = Track(self._next_id, detection.identity, detection.bbox_px, detection)
                self._next_id += 1
                survivors.append(track)
                current.append(track)
        self.tracks = survivors
        return sorted(current, key=lambda track: track.track_id)

    def track_of(self, identity: int) -> Track | None:
        """The live track of a colour identity seen most recently, or None."""
        live = [t for t in self.tracks if t.identity == identity]
        return min(live, key=lambda t: (t.missed_frames, -t.age_frames)) if live else None


def centre_distance_px(a: MarkerDetection, b: MarkerDetection) -> float:
    return float(np.hypot(a.ellipse_centre_px[0] - b.ellipse_centre_px[0], a.ellipse_centre_px[1] - b.ellipse_centre_px[1]))
