"""Frames from a robot's own camera: anything cv2.VideoCapture opens (a V4L2 device, a GStreamer or RTSP URL, a
video file), a ROS image topic (ros:/TOPIC) or a recording's camera-link frames (an MCAP), read on a thread of their own, stamped at capture, the
newest kept and older ones dropped (and counted)."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

import cv2
import numpy as np

REOPEN_S = 1.0  # a live source that failed is opened again this often
JPEG_QUALITY = 98
# full-resolution colour: with 4:2:0 the marker's hue and saturation edges blur by a pixel and its bearing with them
# (q 95 4:4:4 moved bearings 0.063 deg median; q 98 4:4:4 stays under 0.05 deg: tests/agent/links/test_camera.py)
JPEG_PARAMS = (cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY, cv2.IMWRITE_JPEG_SAMPLING_FACTOR,
               cv2.IMWRITE_JPEG_SAMPLING_FACTOR_444)


def encode_jpeg(rgb: np.ndarray) -> bytes | None:
    """An RGB frame as JPEG (cv2.imencode), None if OpenCV cannot encode it."""
    ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), JPEG_PARAMS)
    return jpeg.tobytes() if ok else None
MCAP_SUFFIX = ".mcap"
ROS_SCHEME = "ros:"  # a ROS 1 image topic: ros:/nexus1/usb_cam/image_raw
CAMERA_FRAME_TOPIC_SUFFIX = "/camera_jpeg"  # transport.keys.Keys.vehicle_camera_jpeg


@dataclass(frozen=True)
class CapturedFrame:
    """One frame as read: RGB pixels, when it was captured (time.monotonic() s, or the recording's own time for a
    replay paced on it), its index among the frames the source gave, and the attitude recorded with it (replay)."""

    rgb: np.ndarray  # (H, W, 3) uint8
    captured_monotonic_s: float
    index: int
    quaternion_wxyz: tuple[float, float, float, float] | None = None
    jpeg: bytes | None = None  # the frame JPEG-compressed, when the reader records


class FrameSource(Protocol):
    """What a reader reads. `read()` blocks until the next frame: (pixels, capture monotonic s, source time s or
    None, recorded attitude or None); pixels None at the end of the stream or on a failed read. `live` sources are
    opened again after a failure; a file's end is final; `paced` ones (files) are played at their own frame times."""

    live: bool

    def read(self) -> tuple[np.ndarray | None, float, float | None, tuple | None]: ...
    def close(self) -> None: ...


class VideoCaptureSource:
    """cv2.VideoCapture of `spec`: an integer is a device index, anything else a path or URL."""

    def __init__(self, spec: str) -> None:
        self.spec = spec
        self.live = not Path(spec).is_file()
        self._capture = cv2.VideoCapture(int(spec) if spec.isdigit() else spec)
        if not self._capture.isOpened():
            self._capture.release()
            raise OSError(f"cv2.VideoCapture cannot open {spec!r}")

    def read(self):
        if not self._capture.grab():  # the exposure is here: stamp before decoding
            return None, time.monotonic(), None, None
        captured_s = time.monotonic()
        ok, bgr = self._capture.retrieve()
        if not ok or bgr is None:
            return None, captured_s, None, None
        source_s = None if self.live else self._capture.get(cv2.CAP_PROP_POS_MSEC) / 1e3
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB) if bgr.ndim == 3 and bgr.shape[2] == 3 else bgr
        return rgb, captured_s, source_s, None

    def close(self) -> None:
        self._capture.release()


def recorded_frames(path: Path, agent: int | None = None, camera: str | None = None) -> Iterator:
    """The CompressedFrameMsgs of a recording (the run's log.mcap), in log order: those of `agent` and `camera`
    when given, else those of the first camera-link channel found."""
    import msgspec
    from mcap.reader import make_reader

    from transport.messages import CompressedFrameMsg

    decoder = msgspec.json.Decoder(CompressedFrameMsg)
    topic = None
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages():
            if not channel.topic.endswith(CAMERA_FRAME_TOPIC_SUFFIX) or channel.message_encoding != "json":
                continue
            if topic is None and agent is not None and f"/vehicle/{agent}/" not in channel.topic:
                continue
            topic = topic or channel.topic
            if channel.topic != topic:
                continue
            frame = decoder.decode(message.data)
            if camera is None or frame.camera == camera:
                yield frame


class McapFrameSource:
    """The camera-link frames of a recording, decoded from JPEG (cv2.imdecode), with their capture times."""

    live = False

    def __init__(self, path: str, agent: int | None = None, camera: str | None = None) -> None:
        self._frames = recorded_frames(Path(path), agent, camera)

    def read(self):
        frame = next(self._frames, None)
        if frame is None:
            return None, time.monotonic(), None, None
        bgr = cv2.imdecode(np.frombuffer(frame.data, dtype=np.uint8), cv2.IMREAD_COLOR)
        rgb = None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        if rgb is None:  # an undecodable frame is garbage, not the end
            rgb = np.zeros((0, 0, 3), dtype=np.uint8)
        return rgb, time.monotonic(), frame.time_s, tuple(frame.quaternion_wxyz)

    def close(self) -> None:
        self._frames.close()


def describe_frame(frame) -> str:
    """'WxHxC dtype' of an array, or its type: what a garbage frame was, for the hold reason."""
    if isinstance(frame, np.ndarray):
        shape = frame.shape
        size = "x".join(str(v) for v in ((shape[1], shape[0], *shape[2:]) if len(shape) >= 2 else shape))
        return f"{size} {frame.dtype}"
    return type(frame).__name__


def open_frame_source(spec: str, agent: int | None = None, camera: str | None = None,
                      ros_master_uri: str = "") -> FrameSource:
    """A recording (.mcap), a ROS image topic (ros:/TOPIC: agent/links/ros_camera.py) or anything cv2.VideoCapture
    opens; OSError when it cannot be opened."""
    if spec.startswith(ROS_SCHEME):
        from agent.links.ros_camera import RosImageSource  # rospy only for a ROS camera
        return RosImageSource(spec, f"zenflock_agent_{agent or 0}", ros_master_uri)
    if spec.endswith(MCAP_SUFFIX):
        if not Path(spec).is_file():
            raise OSError(f"no recording {spec!r}")
        return McapFrameSource(spec, agent, camera)
    return VideoCaptureSource(spec)


class FrameReader:
    """Reads one source on its own thread (never the asyncio loop's): `take()` gives the newest frame not yet taken.

    A frame that arrives before the last one was taken replaces it (`dropped` counts those); a frame that is not
    (height, width, 3) uint8 (when a size is given) is `garbage`, counted and never passed on. pace="realtime"
    plays a file at its own frame times; pace="every_frame" hands on every frame (the reader waits for each to be
    taken: offline replay, tests). A live source that fails is opened again every REOPEN_S; `ended` is True while
    it is down, and for good once a file has ended. With `record`, each frame is JPEG-compressed here, off the loop.
    """

    def __init__(self, open_source: Callable[[], FrameSource], *, name: str = "camera",
                 size_px: tuple[int, int] | None = None, pace: str = "realtime", reopen_s: float = REOPEN_S,
                 record: bool = False) -> None:
        if pace not in ("realtime", "every_frame"):
            raise ValueError(f"pace must be realtime or every_frame: got {pace!r}")
        self.name = name
        self.size_px = size_px
        self.pace = pace
        self.reopen_s = reopen_s
        self.record = record
        self._open_source = open_source
        self._condition = threading.Condition()
        self._slot: CapturedFrame | None = None
        self._stop = threading.Event()
        self.frames = 0           # good frames read
        self.dropped = 0          # replaced by a newer one before they were taken
        self.garbage = 0          # not an image of the expected size
        self.ended = False        # the source is down (a live one is being opened again) or a file has ended
        self.finished = False     # a file's end: nothing more will come
        self.last_error = ""
        self.last_garbage = ""    # what the last garbage frame was, e.g. "640x480x3 uint8"
        self.started_monotonic_s = time.monotonic()
        self.last_frame_monotonic_s: float | None = None
        self._thread = threading.Thread(target=self._run, name=f"camera-{name}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------ the reading thread
    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                source = self._open_source()
            except Exception as exc:  # noqa: BLE001 - a camera that cannot be opened now may be later
                self.last_error = f"{type(exc).__name__}: {exc}"
                self.ended = True
                self._stop.wait(self.reopen_s)
                continue
            try:
                self._read_until_end(source)
            finally:
                source.close()
            if not source.live:
                self.finished = True
                return
            self._stop.wait(self.reopen_s)

    def _read_until_end(self, source: FrameSource) -> None:
        first: tuple[float, float] | None = None  # (monotonic, source time) of a paced source's first frame
        while not self._stop.is_set():
            try:
                rgb, captured_s, source_s, quaternion = source.read()
            except Exception as exc:  # noqa: BLE001 - a driver that raises is a source that failed
                self.last_error = f"{type(exc).__name__}: {exc}"
                rgb = None
            if rgb is None:
                self.ended = True
                return
            self.ended = False
            if not self._usable(rgb):
                self.garbage += 1
                self.last_garbage = describe_frame(rgb)
                continue
            self.last_garbage = ""
            if source_s is not None and not source.live:
                if first is None:
                    first = (time.monotonic(), source_s)
                if self.pace == "realtime":
                    self._stop.wait(max(first[0] + (source_s - first[1]) - time.monotonic(), 0.0))
                    captured_s = time.monotonic()  # a replayed frame is captured when it is played
            jpeg = encode_jpeg(rgb) if self.record else None
            self._offer(CapturedFrame(rgb, captured_s, self.frames, quaternion, jpeg))

    def _usable(self, rgb) -> bool:
        if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            return False
        if self.size_px is not None and (rgb.shape[1], rgb.shape[0]) != tuple(self.size_px):
            return False
        return rgb.size > 0

    def _offer(self, frame: CapturedFrame) -> None:
        with self._condition:
            if self.pace == "every_frame":
                self._condition.wait_for(lambda: self._slot is None or self._stop.is_set())
            if self._slot is not None:
                self.dropped += 1
            self._slot = frame
            self.frames += 1
            self.last_frame_monotonic_s = frame.captured_monotonic_s

    # ------------------------------------------------------------ the loop's side
    def take(self) -> CapturedFrame | None:
        """The newest frame not yet taken (None when none came since the last take). Never blocks for long."""
        with self._condition:
            frame, self._slot = self._slot, None
            self._condition.notify_all()
        return frame

    def close(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (a source blocked in read() is left to finish on its own: the thread is a daemon)."""
        self._stop.set()
        with self._condition:
            self._condition.notify_all()
        self._thread.join(timeout_s)
