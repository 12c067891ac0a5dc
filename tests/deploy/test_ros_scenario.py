"""The ROS and ground-vehicle keys of a scenario: what goes with what (one line naming the key), and the plan they
give each agent (namespace, master, base kind) and the world (namespaces, limits, the ROS camera in vision mode)."""

import math

import pytest

from deploy.run.plan import make_plan
from deploy.scenario import ScenarioError, parse_scenario
from transport.session import SessionConfig

ROS = {"mode": "realtime", "agents": {"count": 3, "vehicle": "unicycle", "link": "ros"}, "world": {"serve": "ros"},
       "graph": {"edges": "complete"},
       "ros": {"master": "http://127.0.0.1:11411/"}}


def _with(base: dict, **changes) -> dict:
    data = {k: dict(v) if isinstance(v, dict) else v for k, v in base.items()}
    for dotted, value in changes.items():
        table, _, key = dotted.partition("__")
        if key:
            data.setdefault(table, {})[key] = value
        else:
            data[table] = value
    return data


@pytest.mark.parametrize("changes, message", [
    ({"agents__vehicle": "quadrotor"}, "agents.link = ros needs agents.vehicle = omni or unicycle"),
    ({"mode": "lockstep"}, "agents.link = ros needs mode = realtime"),
    ({"agents__per_process": 3}, "agents.link = ros needs agents.per_process = 1"),
    ({"world__serve": "zenoh"}, "agents.link = ros needs world.serve = ros"),
    ({"agents__link": "zenoh"}, "world.serve = ros needs agents.link = ros"),
    ({"dimension": 3}, "agents.vehicle = unicycle needs dimension = 2"),
    ({"agents__ros_namespaces": ["/a", "/b"]}, "agents.ros_namespaces has 2 names for agents.count = 3"),
    ({"agents__ros_namespaces": ["/a", "/a", "/b"]}, "every robot needs its own namespace"),
    ({"agents__ros_namespaces": ["/a", "b", "/c"]}, "agents.ros_namespaces.1: String should match pattern"),
    ({"ros__master": "ftp://x"}, "ros.master: String should match pattern"),
    ({"agents__ground_lookahead_m": 0.0}, "agents.ground_lookahead_m: Input should be greater than 0"),
])
def test_what_goes_with_what_is_one_line_naming_the_key(changes, message):
    with pytest.raises(ScenarioError, match=message.replace(".", r"\.").replace("(", r"\(")):
        parse_scenario(_with(ROS, **changes))


def test_the_plan_gives_each_agent_its_robot_and_the_world_its_ros_robots():
    scenario = parse_scenario(_with(ROS, agents__ros_namespaces=["/nexus1", "/nexus2", "/nexus3"],
                                    agents__initial_yaw="random"))
    plan = make_plan(scenario, SessionConfig())
    assert plan.world.ros_namespaces == ("/nexus1", "/nexus2", "/nexus3")
    assert plan.world.ros_master_uri == "http://127.0.0.1:11411/" and plan.world.vehicle == "unicycle"
    assert all(abs(y) <= math.pi for y in plan.world.initial_yaws_rad) and len(set(plan.world.initial_yaws_rad)) == 3
    assert [p[2] for p in plan.world.initial_positions_m] == [0.0, 0.0, 0.0]  # on the floor
    a = plan.agents[1]
    assert (a.vehicle_link, a.ros_namespace, a.ground_kind, a.ros_master_uri) == (
        "ros", "/nexus2", "unicycle", "http://127.0.0.1:11411/")
    default = make_plan(parse_scenario(ROS), SessionConfig())
    assert default.world.ros_namespaces == ("/robot_0", "/robot_1", "/robot_2")


def test_vision_over_ros_sees_through_each_robots_ros_camera():
    data = _with(ROS, agents__vehicle="omni", agents__count=2, graph={"edges": [[0, 1]]},
                 sensing={"mode": "vision"}, control={"law": "ibvr"})
    plan = make_plan(parse_scenario(data), SessionConfig())
    a = plan.agents[0]
    assert a.sensing_link == "camera" and a.cameras[0].source == "ros:/robot_0/usb_cam/image_raw"
    assert a.cameras[0].calibration == ""  # its camera_info
    assert a.cameras[0].mount_position_body_m[0] > 0.0  # the camera sits forward on the body, as the world's
    with pytest.raises(ScenarioError, match="sensing.cameras = 1"):
        parse_scenario(_with(data, sensing={"mode": "vision", "cameras": 2}))


def test_a_ros_camera_flag_needs_no_calibration_file_and_a_bad_topic_is_one_line():
    from deploy.nodes.camera_flags import camera_specs
    from deploy.user_errors import UsageError
    scenario = parse_scenario(ROS)
    (spec,) = camera_specs(["ros:/nexus1/usb_cam/image_raw"], [], [], scenario, record=False, pace="realtime")
    assert (spec.source, spec.calibration) == ("ros:/nexus1/usb_cam/image_raw", "")  # its camera_info
    with pytest.raises(UsageError, match="a ROS camera is ros:/TOPIC"):
        camera_specs(["ros:nexus1/image_raw"], [], [], scenario, record=False, pace="realtime")
    with pytest.raises(UsageError, match="--calibration"):  # other sources still need a file
        camera_specs(["ros:/a/image_raw", "0"], [], [], scenario, record=False, pace="realtime")
