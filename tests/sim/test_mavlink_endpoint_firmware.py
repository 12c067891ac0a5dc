"""MavlinkEndpoint behaves like ArduPilot firmware (issue 16): telemetry only on request, its boot, its parameters,
several peers over UDP and TCP. Raw pymavlink clients stand in for ground stations."""

import math
import os
import socket

import pytest

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

from sim.mavlink_endpoint import ARDU_GUIDED, ARDU_STABILIZE, MavlinkEndpoint  # noqa: E402
from sim.mavlink_telemetry import GeodeticOrigin  # noqa: E402
from sim.physics import PhysicsWorld, VehicleSpec, WorldSpec  # noqa: E402
from tests.sim.test_mavlink_endpoint import Rig  # noqa: E402

mavlink = mavutil.mavlink
RED = (1.0, 0.0, 0.0, 1.0)
LOCAL = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED


@pytest.fixture
def rigs():
    made = []

    def make(autopilot="ardupilot", position_m=(0.0, 0.0, 0.0), **options) -> Rig:
        made.append(Rig(autopilot, position_m, streams_on_request=False if options.pop("unasked", False) else True,
                        **options))
        return made[-1]

    yield make
    for rig in made:
        rig.close()


def count(rig: Rig, kind: str) -> int:
    return sum(m.get_type() == kind for m in rig.received)


def test_nothing_but_heartbeat_until_asked_then_set_message_interval_sets_each_rate(rigs):
    rig = rigs(position_m=(0.0, 0.0, 2.0))
    rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, LOCAL, -1)  # undo what Rig asked for: now nobody has
    rig.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1)
    rig.received.clear()
    rig.run(2.0)
    assert {m.get_type() for m in rig.received} == {"HEARTBEAT"}
    assert rig.ask(LOCAL, 10.0) == mavlink.MAV_RESULT_ACCEPTED
    rig.received.clear()
    rig.run(2.0)
    assert 18 <= count(rig, "LOCAL_POSITION_NED") <= 22
    assert rig.ask(LOCAL, 2.0) == mavlink.MAV_RESULT_ACCEPTED  # a rate changed, not added
    rig.received.clear()
    rig.run(2.0)
    assert 3 <= count(rig, "LOCAL_POSITION_NED") <= 5
    assert rig.ask(9999, 1.0) == mavlink.MAV_RESULT_FAILED  # a message it cannot stream


def test_request_data_stream_and_request_message_as_ardupilot_answers_them(rigs):
    rig = rigs(position_m=(0.0, 0.0, 2.0))
    rig.client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_POSITION, 5, 1)
    rig.client.mav.request_data_stream_send(1, 1, mavlink.MAV_DATA_STREAM_EXTENDED_STATUS, 2, 1)
    rig.run(0.1)
    rig.received.clear()
    rig.run(2.0)
    assert 8 <= count(rig, "GLOBAL_POSITION_INT") <= 12 and 3 <= count(rig, "SYS_STATUS") <= 5
    assert count(rig, "AUTOPILOT_VERSION") == 0  # never streamed
    assert rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == \
        mavlink.MAV_RESULT_ACCEPTED
    rig.run(0.1)
    version = rig.last("AUTOPILOT_VERSION")
    assert version.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2 and version.flight_sw_version >> 24 == 4
    assert rig.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == \
        mavlink.MAV_RESULT_ACCEPTED
    rig.run(0.1)
    home = rig.last("HOME_POSITION")
    origin = GeodeticOrigin()
    assert home.latitude * 1e-7 == pytest.approx(origin.latitude_deg, abs=1e-6)
    assert home.altitude * 1e-3 == pytest.approx(origin.altitude_m, abs=0.01)
    gpi = rig.last("GLOBAL_POSITION_INT")
    assert gpi.relative_alt == pytest.approx(2000, abs=30) and gpi.alt * 1e-3 == pytest.approx(586.0, abs=0.05)
    rig.client.mav.command_ack_send(mavlink.MAV_CMD_DO_SET_MODE, 0, 0, 0, 1, 1)  # a ground station's ACK: taken
    rig.run(0.1)
    assert rig.endpoint.counters["acks_received"] == 1 and rig.endpoint.counters["ignored"] == 0


def test_boot_resets_guided_at_ready_and_refuses_to_arm_before_the_position_estimate(rigs):
    rig = rigs(ready_delay_s=1.0, estimate_delay_s=2.5)
    for message in ("EKF_STATUS_REPORT", "SYS_STATUS", "LOCAL_POSITION_NED"):
        assert rig.ask(getattr(mavlink, f"MAVLINK_MSG_ID_{message}"), 4.0) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.set_mode(ARDU_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_FAILED
    assert rig.last("STATUSTEXT").text == "Arm: Need Position Estimate"
    rig.run(1.2)  # "ArduPilot Ready": GUIDED back to STABILIZE
    texts = [m.text for m in rig.received if m.get_type() == "STATUSTEXT"]
    assert "ArduPilot Ready" in texts and rig.endpoint.mode == ARDU_STABILIZE
    assert count(rig, "LOCAL_POSITION_NED") == 0  # asked for, but there is no EKF origin yet
    assert not rig.last("EKF_STATUS_REPORT").flags & mavlink.EKF_POS_HORIZ_ABS
    assert not rig.last("SYS_STATUS").onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    rig.run(1.5)
    assert rig.last("EKF_STATUS_REPORT").flags & mavlink.EKF_POS_HORIZ_ABS
    assert rig.last("SYS_STATUS").onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
    assert count(rig, "LOCAL_POSITION_NED") >= 1
    assert rig.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1) == mavlink.MAV_RESULT_ACCEPTED


def test_parameters_over_the_parameter_protocol_and_what_they_set(rigs):
    rig = rigs(position_m=(0.0, 0.0, 2.0))
    rig.client.mav.param_request_list_send(1, 1)
    rig.run(0.1)
    values = {m.param_id: m.param_value for m in rig.received if m.get_type() == "PARAM_VALUE"}
    assert values == {"SYSID_THISMAV": 1.0, "GUID_TIMEOUT": 3.0, "DISARM_DELAY": 10.0, "WPNAV_SPEED": 200.0}
    rig.received.clear()
    rig.client.mav.param_request_read_send(1, 1, b"DISARM_DELAY", -1)
    rig.client.mav.param_set_send(1, 1, b"GUID_TIMEOUT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    rig.client.mav.param_set_send(1, 1, b"NO_SUCH_PARAM", 1.0, mavlink.MAV_PARAM_TYPE_REAL32)
    rig.run(0.1)
    echoed = [(m.param_id, m.param_value, m.param_index, m.param_count) for m in rig.received
              if m.get_type() == "PARAM_VALUE"]
    assert echoed == [("DISARM_DELAY", 10.0, 2, 4), ("GUID_TIMEOUT", 1.0, 1, 4)]  # the unknown one: no answer
    assert rig.set_mode(ARDU_GUIDED) == mavlink.MAV_RESULT_ACCEPTED
    rig.stream(0.5, v=(1.0, 0.0, 0.0))
    rig.run(1.5)  # GUID_TIMEOUT is now 1 s: the velocity target has timed out
    assert rig.endpoint.counters["setpoint_timeouts"] == 1


def test_a_second_ground_station_on_the_udp_socket_is_answered_too(rigs):
    rig = rigs(position_m=(0.0, 0.0, 2.0))
    host, port = rig.endpoint.local_address
    second = mavutil.mavlink_connection(f"udpout:{host}:{port}", source_system=200, source_component=190)
    try:
        second.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        rig.run(1.5)
        seen = []
        while (msg := second.recv_msg()) is not None:
            seen.append(msg.get_type())
        assert "HEARTBEAT" in seen and "LOCAL_POSITION_NED" in seen  # the first station's streams, watched
        assert count(rig, "LOCAL_POSITION_NED") >= 30  # and the first still gets them
    finally:
        second.close()


def test_tcp_server_like_sitl_serial0_serves_two_clients():
    world = PhysicsWorld(WorldSpec(vehicles=(VehicleSpec(0, "quadrotor", (0.0, 0.0, 2.0), RED),)))
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    endpoint = MavlinkEndpoint(world, 0, f"tcpin:127.0.0.1:{port}", "ardupilot", estimate_delay_s=0.0)
    clients = [mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=240 + k, source_component=190)
               for k in range(2)]
    try:
        received = [[], []]

        def run(seconds: float) -> None:
            for _ in range(round(seconds / 0.02)):
                world.step(0.02)
                endpoint.poll(world.time_s)
                for k, client in enumerate(clients):
                    while (msg := client.recv_msg()) is not None:
                        received[k].append(msg)

        run(0.1)
        clients[0].mav.command_long_send(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, LOCAL, 1e5, 0, 0, 0, 0, 0)
        run(1.5)
        for k in range(2):
            kinds = [m.get_type() for m in received[k]]
            assert kinds.count("HEARTBEAT") >= 1 and kinds.count("LOCAL_POSITION_NED") >= 10
        acks = [m for m in received[1] if m.get_type() == "COMMAND_ACK"]
        assert acks and acks[0].target_system == 240  # everyone hears it; it names who asked
        position = next(m for m in reversed(received[1]) if m.get_type() == "LOCAL_POSITION_NED")
        assert position.z == pytest.approx(-2.0, abs=0.05) and math.isfinite(position.x)
    finally:
        for client in clients:
            client.close()
        endpoint.close()
        world.close()


def test_streaming_unasked_is_still_available_for_old_ground_stations(rigs):
    rig = rigs(position_m=(0.0, 0.0, 2.0), unasked=True)
    rig.received.clear()
    rig.run(1.0)
    assert 20 <= count(rig, "LOCAL_POSITION_NED") <= 30 and 20 <= count(rig, "ATTITUDE") <= 30
