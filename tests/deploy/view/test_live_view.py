"""The live view without a browser: what the feed hands the view (from a run's traffic and from log.mcap), the
ghost's alignment, edge colours, the viewer's URL, and the CLI's refusals."""

from __future__ import annotations

import numpy as np
import pytest

from deploy.run.recorder import Recorder
from deploy.view.feed import LiveFeed, feed_from_mcap
from deploy.view.server import viewer_url
from tests.deploy.conftest import zenflock
from transport.keys import Keys
from transport.messages import (CameraImage, CameraMsg, Counters, DetectionsMsg, MarkerSeen, OpsMsg, StatusMsg,
                                TruthMsg, encode)


class RecordingView:
    """The calls a SwarmView would get, kept in order."""

    def __init__(self) -> None:
        self.calls: list[tuple] = []
        self.dead: set[int] = set()
        self._next_camera_s: dict[int, float] = {}

    def truth(self, msg):
        self.calls.append(("truth", msg.time_s))

    def status(self, msg):
        self.calls.append(("status", msg.agent, msg.state))

    def world_status(self, msg):
        self.calls.append(("world", msg.time_s))

    def wants_camera(self, agent, time_s):
        return time_s >= self._next_camera_s.get(agent, -1.0)

    def camera(self, msg):
        self.calls.append(("camera", msg.agent, msg.time_s))
        self._next_camera_s[msg.agent] = msg.time_s + 1.0

    def detections(self, msg):
        self.calls.append(("detections", msg.agent, msg.step))

    def ops(self, msg, time_s):
        self.calls.append(("ops", msg.verb, time_s))

    def death(self, agent, time_s):
        self.dead.add(agent)
        self.calls.append(("death", agent, time_s))

    def rejoin(self, agent, time_s):
        self.dead.discard(agent)
        self.calls.append(("rejoin", agent, time_s))


def _truth(t: float, n: int = 3) -> TruthMsg:
    return TruthMsg(step=round(t * 100), time_s=t, positions_m=[(float(i), 0.0, 1.0) for i in range(n)],
                    velocities_world_mps=[(0.0, 0.0, 0.0)] * n, quaternions_wxyz=[(1.0, 0.0, 0.0, 0.0)] * n,
                    holding=[False] * n)


def _detections(agent: int, step: int, t: float, neighbours=(2,)) -> DetectionsMsg:
    return DetectionsMsg(agent=agent, step=step, time_s=t, detections=[
        MarkerSeen(neighbour=j, camera="front", centre_px=(2.0, 1.0), axes_px=(2.0, 1.0), angle_deg=0.0, range_m=1.5)
        for j in neighbours])


def _camera(agent: int, t: float, step: int = 1) -> CameraMsg:
    image = CameraImage(name="front", width_px=4, height_px=2, intrinsics_px=(2.0, 2.0, 2.0, 1.0),
                        mount_position_body_m=(0.0, 0.0, 0.0), mount_rotation_body_camera=(1, 0, 0, 0, 1, 0, 0, 0, 1),
                        rgb=bytes(4 * 2 * 3))
    return CameraMsg(agent=agent, step=step, time_s=t, quaternion_wxyz=(1.0, 0.0, 0.0, 0.0),
                     marker_offset_body_m=(0.0, 0.0, 0.0), images=[image])


def test_the_live_feed_hands_over_truth_status_ops_and_deaths_and_only_wanted_camera_frames():
    keys = Keys("viewtest")
    view = RecordingView()
    feed = LiveFeed(view, keys, agent_count=3)
    feed.take(keys.world_truth(), encode(_truth(0.5)))
    feed.take(keys.agent_status(1), encode(StatusMsg(agent=1, step=5, time_s=0.5, state="holding",
                                                     counters=Counters(), live_neighbours=[])))
    feed.take(keys.vehicle_camera(2), encode(_camera(2, 0.5)))
    feed.take(keys.vehicle_camera(2), encode(_camera(2, 0.6)))  # within the view's camera period: not decoded
    feed.take(keys.vehicle_detections(2), encode(_detections(2, 1, 0.5)))
    feed.take(keys.vehicle_detections(2), encode(_detections(2, 1, 0.5, neighbours=(7,))))  # no agent 7: rejected
    feed.take(keys.world_truth(), b"not a message")  # undecodable: dropped, the feed goes on
    feed.liveliness(keys.agent_alive(0), "delete")
    feed.liveliness(keys.agent_alive(0), "put")
    feed.take(keys.ops("stop"), encode(OpsMsg(verb="stop")))
    feed.liveliness(keys.agent_alive(1), "delete")  # after ops/stop: a shutdown, not a death
    assert view.calls == [("truth", 0.5), ("status", 1, "holding"), ("camera", 2, 0.5), ("detections", 2, 1),
                          ("death", 0, 0.5),
                          ("rejoin", 0, 0.5), ("ops", "stop", 0.5)]
    assert feed.done


def test_the_replay_reads_truth_status_and_ops_back_from_log_mcap(tmp_path):
    keys = Keys("viewtest")
    recorder = Recorder(tmp_path / "log.mcap", lockstep=True)
    recorder.record(keys.world_truth(), encode(_truth(0.0)), 0.0)
    recorder.record(keys.ops("start"), encode(OpsMsg(verb="start")), 0.0)
    recorder.record(keys.world_truth(), encode(_truth(0.1)), 0.1)
    recorder.record(keys.agent_status(2), encode(StatusMsg(agent=2, step=10, time_s=0.1, state="running",
                                                           counters=Counters(), live_neighbours=[0])), 0.1)
    recorder.record(keys.vehicle_cmd(0), b"\x00raw", 0.1)  # neither decodable nor drawn
    recorder.record(keys.vehicle_detections(1), encode(_detections(1, 10, 0.1)), 0.1)
    recorder.close()
    view = RecordingView()
    assert feed_from_mcap(view, tmp_path / "log.mcap") == 5
    assert view.calls == [("truth", 0.0), ("ops", "start", 0.0), ("truth", 0.1), ("status", 2, "running"),
                          ("detections", 1, 10)]


class LoggedCalls:
    """A rerun RecordingStream's `set_time` and `log`, kept as (time_s, entity path, archetype)."""

    def __init__(self) -> None:
        self.time_s = 0.0
        self.logged: list[tuple[float, str, object]] = []

    def set_time(self, timeline, duration):
        self.time_s = duration

    def log(self, path, archetype, static=False):
        self.logged.append((self.time_s, path, archetype))

    def at(self, path: str) -> list[tuple[float, str]]:
        return [(t, type(a).__name__) for t, p, a in self.logged if p == path]


def test_a_robots_detections_are_outlined_on_the_camera_frame_they_came_from():
    live_view = pytest.importorskip("deploy.view.live_view", reason="the [view] extra (rerun-sdk) is not installed")
    calls = LoggedCalls()
    view = live_view.SwarmView(calls, None, [])
    path = "/cameras/2/front/detections"
    view.camera(_camera(2, 1.0, step=50))
    view.camera(_camera(2, 1.2, step=60))  # within the camera period: not drawn
    view.detections(_detections(2, 60, 1.2))  # of a frame the view did not draw
    assert calls.at(path) == [(1.0, "Clear")]  # a drawn frame starts without the previous frame's outlines
    view.detections(_detections(2, 50, 1.05, neighbours=(0, 3)))  # arrives later, drawn at its frame's time
    (time_s, _, strips), = [c for c in calls.logged if c[1] == path][1:]
    assert time_s == 1.0 and type(strips).__name__ == "LineStrips2D"
    assert [str(x) for x in strips.labels.as_arrow_array().to_pylist()] == ["0: 1.5 m", "3: 1.5 m"]
    outline = np.asarray(strips.strips.as_arrow_array().to_pylist()[0])
    assert np.allclose(outline.mean(axis=0), (2.0, 1.0), atol=0.1)  # centred on the ellipse
    assert np.allclose(np.ptp(outline, axis=0), (2.0, 1.0), atol=0.02)  # full axes 2 x 1 px
    view.camera(_camera(2, 2.0, step=100))
    view.detections(_detections(2, 100, 2.05, neighbours=()))  # nothing used in this frame: none drawn
    assert calls.at(path)[-2:] == [(2.0, "Clear"), (2.0, "Clear")]


def test_an_ellipse_outline_turns_with_its_angle():
    live_view = pytest.importorskip("deploy.view.live_view", reason="the [view] extra (rerun-sdk) is not installed")
    outline = live_view.ellipse_outline_px((10.0, 20.0), (8.0, 2.0), 90.0)  # first axis along image y
    assert np.allclose(np.ptp(outline, axis=0), (2.0, 8.0), atol=0.05)
    assert np.allclose(outline[0], (10.0, 24.0))


def test_detections_without_recorded_frames_are_drawn_at_the_camera_period():
    live_view = pytest.importorskip("deploy.view.live_view", reason="the [view] extra (rerun-sdk) is not installed")
    calls = LoggedCalls()
    view = live_view.SwarmView(calls, None, [])
    for k in range(25):  # 10 Hz of frames over 2.5 s, none of them recorded
        view.detections(_detections(1, k, 0.1 * k))
    assert [t for t, _ in calls.at("/cameras/1/front/detections")] == pytest.approx([0.0, 1.0, 2.0])


def test_the_viewer_url_is_loopback_with_the_stream_and_no_welcome_screen():
    assert viewer_url(9090, 9876) == ("http://127.0.0.1:9090/?url=rerun%2Bhttp%3A%2F%2F127.0.0.1%3A9876%2Fproxy"
                                      "&hide_welcome_screen")


def test_the_ghost_is_the_desired_formation_moved_scaled_and_turned_onto_the_robots():
    live_view = pytest.importorskip("deploy.view.live_view", reason="the [view] extra (rerun-sdk) is not installed")
    desired = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.5], [1.0, 1.7, 0.0], [0.3, -1.0, 0.2]])
    edges = [(0, 1), (1, 2), (2, 3), (3, 0), (0, 2)]
    yaw = 0.7
    turn = np.array([[np.cos(yaw), -np.sin(yaw), 0.0], [np.sin(yaw), np.cos(yaw), 0.0], [0.0, 0.0, 1.0]])
    robots = np.array([5.0, -2.0, 3.0]) + 1.8 * desired @ turn.T
    assert np.allclose(live_view.aligned_formation(robots, desired, edges, heading_free=True), robots)
    shared = live_view.aligned_formation(robots, desired, edges, heading_free=False)  # heading is part of the error
    assert np.allclose(shared.mean(axis=0), robots.mean(axis=0)) and not np.allclose(shared, robots, atol=0.1)


def test_edges_go_from_green_at_no_error_to_red_at_thirty_degrees():
    live_view = pytest.importorskip("deploy.view.live_view", reason="the [view] extra (rerun-sdk) is not installed")
    colours = live_view.edge_colours(np.array([0.0, 15.0, 30.0, 90.0]))
    assert colours[0].tolist() == [0, 220, 40] and colours[2].tolist() == [255, 0, 0] == colours[3].tolist()
    assert 0 < colours[1][0] < 255 and 0 < colours[1][1] < 220


@pytest.mark.processes
def test_view_refuses_a_folder_without_a_log_and_view_port_needs_view(tmp_path):
    result = zenflock("view", str(tmp_path), "--for", "0", timeout_s=60)
    assert result.returncode == 2 and result.stderr.startswith("error: ") and "log.mcap" in result.stderr
    assert len(result.stderr.strip().splitlines()) == 1
    result = zenflock("run", "scenarios/quad3.toml", "--view-port", "9999", timeout_s=60)
    assert result.returncode == 2 and result.stderr.strip() == "error: --view-port needs --view"
