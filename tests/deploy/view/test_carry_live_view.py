"""The carrying run's view without a browser: what the feed hands the view (legs, pushes, cuts) and what the view
logs for one world state (object, bases, arms, grasp points, the push's force arrow, tracking error)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from deploy.view.carry_feed import CarryFeed
from tests.deploy.view.test_live_view import LoggedCalls
from transport.carry_messages import CarryStateMsg, CutMsg, PushMsg
from transport.keys import Keys
from transport.messages import encode

POSES = ((0.5, 0.0, math.pi), (-0.25, 0.433, -math.pi / 3), (-0.25, -0.433, math.pi / 3))  # facing the object
EE_IN_BASE = ((0.38, 0.0, 0.45), (0.38, 0.0, 0.45), (0.38, 0.0, 0.45))


def _state(t: float, *, force=(0.0, 0.0, 0.0), carry_time_s: float | None = None) -> CarryStateMsg:
    return CarryStateMsg(step=round(t * 100), time_s=t, base_poses=POSES, base_stamps_s=(t, t, t),
                         object_position_m=(0.1, 0.0, 0.45), object_rpy_rad=(0.0, 0.0, math.pi / 2),
                         object_stamp_s=t, arm_ee_in_base_m=EE_IN_BASE, grippers_closed=True,
                         operator_contact=any(force), carry_time_s=carry_time_s, operator_force_n=force)


class RecordingCarryView:
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def leg(self, name, reference):
        self.calls.append(("leg", name, None if reference is None else reference(0.0)))

    def state(self, msg):
        self.calls.append(("state", msg.time_s))

    def push(self, msg):
        self.calls.append(("push", msg.dx_m))

    def cut(self, msg):
        self.calls.append(("cut", msg.base))


def test_the_carry_feed_starts_a_leg_when_the_world_clock_starts_again_and_hands_over_pushes_and_cuts():
    keys = Keys("carry")
    view = RecordingCarryView()
    feed = CarryFeed(view, keys, ["fixed", "rotating"], lambda leg: (lambda t: leg))
    feed.take(keys.carry_state(), encode(_state(0.0)))
    feed.take(keys.carry_state(), encode(_state(0.01)))
    feed.take(keys.ops("push"), encode(PushMsg(dx_m=0.05)))
    feed.take(keys.ops("cut"), encode(CutMsg(base=1, duration_s=1.0)))
    feed.take(keys.ops("push"), b"not a push")  # dropped, the feed goes on
    feed.take(keys.carry_state(), encode(_state(0.0)))  # the second leg's world
    assert view.calls == [("leg", "fixed", "fixed"), ("state", 0.0), ("state", 0.01), ("push", 0.05), ("cut", 1),
                          ("leg", "rotating", "rotating"), ("state", 0.0)]


def _view(calls, reference=None):
    carry_live_view = pytest.importorskip("deploy.view.carry_live_view", reason="the [view] extra is not installed")
    view = carry_live_view.CarryView(calls, object_radius_m=0.14, object_half_height_m=0.06, base_radius_m=0.22,
                                     base_height_m=0.25)
    view.start()
    view.leg(None, reference)
    return view


def _logged(calls, path):
    found = [a for _, p, a in calls.logged if p == path]
    assert found, f"nothing logged at {path}"
    return found[-1]


def _column(archetype, name):
    return np.asarray(getattr(archetype, name).as_arrow_array().to_pylist(), dtype=float)


def test_one_world_state_draws_the_object_the_bases_their_grasp_points_and_the_push():
    calls = LoggedCalls()
    view = _view(calls, reference=lambda t: np.array([0.0, 0.5, math.pi / 2]))
    view.state(_state(1.0, force=(20.0, -5.0, 0.0), carry_time_s=0.5))
    obj = _logged(calls, "/world/object")
    assert type(obj).__name__ == "Cylinders3D" and np.allclose(_column(obj, "centers"), [[0.1, 0.0, 0.45]])
    assert np.allclose(_column(obj, "radii"), [0.14]) and np.allclose(_column(obj, "lengths"), [0.12])
    assert np.allclose(_column(_logged(calls, "/world/bases"), "centers")[:, :2], np.array(POSES)[:, :2])
    grasp = _column(_logged(calls, "/world/grasp_points"), "positions")
    # each end effector 0.38 m ahead of its base, which faces the object: 0.12 m from the object's axis
    assert np.allclose(np.linalg.norm(grasp[:, :2], axis=1), 0.12, atol=1e-3) and np.allclose(grasp[:, 2], 0.45)
    push = _logged(calls, "/world/push")
    vectors, origins = _column(push, "vectors"), _column(push, "origins")
    assert type(push).__name__ == "Arrows3D" and np.allclose(vectors, [[0.4, -0.1, 0.0]])  # 2 cm per newton
    rim = np.array([0.1, 0.0, 0.45 + 0.06]) - 0.14 * np.array([20.0, -5.0, 0.0]) / np.hypot(20.0, 5.0)
    assert np.allclose(origins + vectors, [rim])  # the arrow ends on the object's side (at its top), pushing it
    # the formation's centre is the bases' mean (0, 0): 0.5 m from the reference, 0.1 m from the object
    assert float(_column(_logged(calls, "/metrics/tracking_error_m"), "scalars")[0]) == pytest.approx(0.5)
    assert float(_column(_logged(calls, "/metrics/displacement_m"), "scalars")[0]) == pytest.approx(0.1)
    view.state(_state(1.05))  # within the view's period: not drawn
    view.state(_state(1.1))  # the hand let go: no arrow
    assert type(_logged(calls, "/world/push")).__name__ == "Clear"
    assert [t for t, p, _ in calls.logged if p == "/world/object"] == pytest.approx([1.0, 1.1])


def test_a_second_leg_follows_the_first_on_the_timeline():
    calls = LoggedCalls()
    view = _view(calls)
    view.state(_state(0.0))
    view.state(_state(30.0))
    view.leg("rotating", None)
    view.state(_state(0.0))
    assert [t for t, p, _ in calls.logged if p == "/world/object"] == pytest.approx([0.0, 30.0, 30.0])
    assert not any(p == "/metrics/tracking_error_m" and type(a).__name__ == "Scalars"
                   for _, p, a in calls.logged)  # no reference (the operator steers): no tracking error


@pytest.mark.processes
def test_zenflock_view_serves_a_carrying_runs_recording_and_run_refuses_what_a_carrying_run_takes_not(tmp_path):
    carry_live_view = pytest.importorskip("deploy.view.carry_live_view", reason="the [view] extra is not installed")
    from deploy.view.live_view import close_recording
    from tests.deploy.conftest import zenflock
    run_dir = tmp_path / "carry-push"
    run_dir.mkdir()
    recording = carry_live_view.open_carry_recording("carry-push", [run_dir / "run.rrd"])
    view = carry_live_view.CarryView(recording, 0.14, 0.06, 0.22, 0.25)
    view.start()
    view.state(_state(0.0))
    close_recording(recording)
    result = zenflock("view", str(run_dir), "--for", "0", timeout_s=60)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("view: http://127.0.0.1:") and f"replayed {run_dir / 'run.rrd'}" in result.stdout
    result = zenflock("run", "scenarios/carry-push.toml", "--agents", "3", "--out", str(tmp_path / "out"),
                      timeout_s=60)
    assert result.returncode == 2 and result.stderr.strip() == (
        "error: scenarios/carry-push.toml: a carrying scenario takes none of --agents (zenflock carry)")
    result = zenflock("carry", "carry-push", "--view-port", "9999", "--out", str(tmp_path / "out"), timeout_s=60)
    assert result.returncode == 2 and result.stderr.strip() == "error: --view-port needs --view"
    assert not (tmp_path / "out").exists()
