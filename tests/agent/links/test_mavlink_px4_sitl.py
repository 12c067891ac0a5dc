"""The unmodified adapter against PX4's own firmware: one PX4 SITL with its built-in SIH quadrotor (ZENFLOCK_PX4, the
build folder), no hand-sent messages. Connect (PX4's arming checks passed), arm on the first attempt, take off to
2 m above home, 5 s of 0.5 m/s east, hold, land, disarm, reap. The distance flown is measured on SIH's ground truth
(HIL_STATE_QUATERNION, asked for on the same link) as well as on PX4's own estimate. Real time: 40-60 s each (PX4 SIH passes its heading check 5-90 s after boot).

Measured (issue 33, PX4 main 02e73e3b): the adapter streams what PX4 asks (OFFBOARD held all leg, velocity-only type
mask 0x0DC7 in LOCAL_NED, the same 0.5 m/s east in every setpoint, 20-25 Hz). The legs on the truth still vary from
boot to boot, from -1.3 to 2.4 m east and up to 1.7 m sideways, at load 1.6 as at load 40-60. PX4's own log (ulog,
read with pyulog) says where: after take-off its EKF2's state leaves the truth, with an accelerometer bias SIH does not
simulate (-0.40 m/s2 on x, its EKF2_ABL_LIM limit, by 30 s; with bias learning off the legs are no better), its tilt
2-3 deg off and its velocity up to 0.73 m/s off (std 0.30); in its own position hold the truth wanders 2.2 m.
Meanwhile the GNSS velocity it fuses is within 0.08 m/s of the truth, SIH's accelerometer within 1.8 deg and 6 % of
the truth's specific force, PX4's clock 98 % of the wall clock and the lockstep IMU interval exactly 4 ms.
PX4 steers its own estimate onto the command; the estimate, not the command, is off. So the distance is an expected
failure here, kept to measure it, and the first test asserts only what the adapter controls."""

from __future__ import annotations

import asyncio
import logging
import time

import numpy as np
import pytest

from agent.links.mavlink import MavlinkVehicle, mavlink
from agent.links.swarm_frame import enu_from_geodetic
from deploy.hosts.px4_sitl import PX4_ENV, Px4Instance, free_instance, px4_build_dir
from transport.messages import Counters

pytestmark = [pytest.mark.processes, pytest.mark.slow]

VELOCITY_ENU_MPS = np.array([0.5, 0.0, 0.0])  # east
VELOCITY_S = 5.0
SETPOINT_PERIOD_S = 0.05  # the agent's 20 Hz loop
TRUTH_INTERVAL_US = 20000.0  # HIL_STATE_QUATERNION at 50 Hz
HOME = (47.397742, 8.545594, 488.0)  # PX4 SITL's default home


class TruthRecordingVehicle(MavlinkVehicle):
    """The adapter as it is, plus SIH's ground truth (HIL_STATE_QUATERNION: lat, lon, alt) kept for the test."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.truth: tuple[float, float, float] | None = None

    def _handle(self, msg, now: float) -> None:
        if msg.get_type() == "HIL_STATE_QUATERNION":
            self.truth = (msg.lat * 1e-7, msg.lon * 1e-7, msg.alt * 1e-3)
            return
        super()._handle(msg, now)


@pytest.fixture
def px4(tmp_path):
    build = px4_build_dir()
    if build is None:
        pytest.skip(f"{PX4_ENV} is unset: it names a locally built PX4 SITL build folder (build/px4_sitl_default)")
    instance = Px4Instance.start(build, tmp_path / "px4", instance=free_instance(), home=HOME)
    yield instance
    instance.stop()


def _fly_east_leg(px4) -> dict:
    times: dict[str, float] = {}
    start = time.monotonic()

    async def fly() -> dict:
        vehicle = TruthRecordingVehicle(px4.url, "px4", Counters())
        try:
            reasons = []
            connecting = asyncio.ensure_future(vehicle.connect(timeout_s=150.0))  # some boots: ~90 s
            while not connecting.done():
                reasons.append(vehicle.status_reason)
                await asyncio.sleep(0.2)
            await connecting
            times["connected_s"] = time.monotonic() - start
            vehicle._send_stream_command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                         (float(mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION), TRUTH_INTERVAL_US))
            await vehicle.arm_and_takeoff(2.0, timeout_s=60.0)
            times["at_2m_s"] = time.monotonic() - start
            for _ in range(100):  # 1 s: the hold settles
                vehicle.poll()
                await asyncio.sleep(0.01)
            before = (vehicle.latest_state().position_m.copy(), vehicle.truth)
            modes = set()
            step = 0
            leg_start = time.monotonic()
            while (t := time.monotonic() - leg_start) < VELOCITY_S:
                vehicle.send_velocity(VELOCITY_ENU_MPS, 0.0, step=step, time_s=t)
                vehicle.poll()
                modes.add(vehicle.mode)
                step += 1
                await asyncio.sleep(SETPOINT_PERIOD_S)
            vehicle.hold(step=step, time_s=VELOCITY_S)
            for _ in range(200):  # 2 s: stopped and held
                vehicle.poll()
                await asyncio.sleep(0.01)
            after = (vehicle.latest_state().position_m.copy(), vehicle.truth)
            reading = await vehicle.land_and_disarm(timeout_s=60.0)
            times["landed_s"] = time.monotonic() - start
            return {"before": before, "after": after, "landed": reading.landed, "armed": vehicle.armed,
                    "errors": list(vehicle.errors), "arm_retries": vehicle.stats["arm_retries"],
                    "reasons": reasons, "rejected": vehicle.counters.rejected, "modes": modes,
                    "guided": vehicle.profile.guided_mode}
        finally:
            vehicle.close()

    flown = asyncio.run(fly())
    assert px4.process.poll() is None, px4.log_tail()
    (estimate_0, truth_0), (estimate_1, truth_1) = flown["before"], flown["after"]
    assert truth_0 is not None and truth_1 is not None, "no HIL_STATE_QUATERNION from SIH"
    flown["moved_truth"] = enu_from_geodetic(truth_1, truth_0)
    flown["moved_estimate"] = estimate_1 - estimate_0
    waited_for = sorted({r for r in flown["reasons"] if r})
    print(f"PX4 SIH: {times}; east leg moved (truth ENU) {flown['moved_truth'].round(2).tolist()} m, "
          f"(PX4's estimate) {flown['moved_estimate'].round(2).tolist()} m; arm retries {flown['arm_retries']}; "
          f"waited for {waited_for}")
    return flown


def test_adapter_flies_px4_sih_arms_first_time_holds_offboard_through_the_leg_and_lands(px4, caplog):
    caplog.set_level(logging.INFO, logger="agent.links.mavlink")
    flown = _fly_east_leg(px4)
    assert flown["errors"] == [] and flown["arm_retries"] == 0  # armed on the first attempt
    assert any("arming checks" in r for r in flown["reasons"])  # and said what it waited for meanwhile
    assert flown["modes"] == {flown["guided"]}  # OFFBOARD the whole leg
    assert flown["landed"] and not flown["armed"] and flown["rejected"] == 0
    assert px4.stop() is not None and px4.process.poll() is not None  # reaped


@pytest.mark.xfail(reason="PX4 SIH's EKF2 estimate leaves its ground truth after take-off (velocity up to 0.7 m/s "
                          "off, tilt 2-3 deg; its own position hold wanders 2.2 m), measured in issue 33: 0.5 m/s "
                          "east for 5 s moved the truth -1.3 to 2.4 m east, up to 1.7 m sideways",
                   strict=False)
def test_px4_sih_east_leg_covers_the_commanded_distance_on_the_ground_truth(px4):
    flown = _fly_east_leg(px4)
    moved = flown["moved_truth"]
    assert 2.2 <= moved[0] <= 2.8 and abs(moved[1]) < 0.3 and abs(moved[2]) < 0.3, moved
