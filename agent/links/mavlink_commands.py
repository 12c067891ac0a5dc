"""MAVLink command plans for the vehicle adapter: autopilot mode profiles, COMMAND_LONG with ACK, retry and refusals."""

from __future__ import annotations

import os

os.environ["MAVLINK20"] = "1"  # before pymavlink is imported: MAVLink 2 framing

import logging  # noqa: E402
import math  # noqa: E402
from collections import deque  # noqa: E402
from dataclasses import dataclass, field  # noqa: E402
from typing import Callable  # noqa: E402

import numpy as np  # noqa: E402
from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink
log = logging.getLogger("agent.links.mavlink")  # one logger for the adapter and its command plans

ACK_TIMEOUT_S = 1.0
MAX_ATTEMPTS = 3
DENIED_RETRY_PERIOD_S = 0.5
DENIED_RETRY_WINDOW_S = 6.0  # PX4 OFFBOARD: keep streaming and asking this long
ENGAGE_RETRY_PERIOD_S = 2.0
MODE_CONFIRM_S = 2.5  # a DO_SET_MODE ACK is confirmed by a HEARTBEAT in the mode (1 Hz) within this long
OFFBOARD_PRESTREAM_S = 0.2  # PX4 wants a recent setpoint (within COM_OF_LOSS_T) before OFFBOARD: a few, at 25 Hz
FORCE_DISARM_MAGIC = 21196.0


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    return (main_mode << 16) | (sub_mode << 24)


@dataclass(frozen=True)
class AutopilotProfile:
    name: str
    guided_mode: int  # the custom_mode we fly in
    set_mode_params: tuple[float, float]  # DO_SET_MODE param2, param3 for it
    hold_modes: tuple[int, ...]  # custom modes that hold position
    prestream: bool  # setpoints must stream before the mode switch
    prearm_from_sys_status: bool = False  # armable only with SYS_STATUS's PREARM_CHECK health bit (PX4)
    signing: bool = True  # the firmware checks MAVLink 2 signatures once given a key (SETUP_SIGNING)


PROFILES = {
    "ardupilot": AutopilotProfile("ardupilot", 4, (4.0, 0.0), (5, 17), False),  # GUIDED; LOITER, BRAKE
    # OFFBOARD; LOITER, POSCTL. PX4's mavlink module (main, 2026-03) has no MAVLink 2 signing: it ignores SETUP_SIGNING
    "px4": AutopilotProfile("px4", px4_custom_mode(6), (6.0, 0.0),
                            (px4_custom_mode(4, 3), px4_custom_mode(3)), True, prearm_from_sys_status=True,
                            signing=False),
}
COMMAND_NAMES = {mavlink.MAV_CMD_COMPONENT_ARM_DISARM: "MAV_CMD_COMPONENT_ARM_DISARM",
                 mavlink.MAV_CMD_NAV_TAKEOFF: "MAV_CMD_NAV_TAKEOFF", mavlink.MAV_CMD_NAV_LAND: "MAV_CMD_NAV_LAND",
                 mavlink.MAV_CMD_DO_SET_MODE: "MAV_CMD_DO_SET_MODE"}
RESULT_NAMES = {value: entry.name.removeprefix("MAV_RESULT_")
                for value, entry in mavlink.enums["MAV_RESULT"].items()}


class MavlinkCommandError(RuntimeError):
    """A command the autopilot refused or never acknowledged, e.g. "MAV_CMD_NAV_TAKEOFF refused: DENIED"."""


@dataclass
class CommandStep:
    """One COMMAND_LONG of a plan, with its attempts and retry rules."""

    command: int
    params: tuple[float, ...]
    retry_denied: bool = False
    retry_temporarily_rejected: bool = False  # PX4 arming: its checks may lag the SYS_STATUS we waited for
    attempts: int = 0
    next_send_s: float = -math.inf
    ack_deadline_s: float = math.inf
    denied_deadline_s: float | None = None
    done: bool = False

    @property
    def name(self) -> str:
        return COMMAND_NAMES.get(self.command, f"MAV_CMD {self.command}")


@dataclass
class PrestreamStep:
    seconds: float


@dataclass
class CallStep:
    fn: Callable[[], None] = field(repr=False)


@dataclass
class UntilStep:
    """Wait (unbounded: the caller's helper has the timeout) until `ready()`, e.g. the autopilot's position estimate."""

    ready: Callable[[], bool] = field(repr=False)
    what: str = ""


@dataclass
class ConfirmModeStep:
    """Wait for a HEARTBEAT showing the guided mode; send DO_SET_MODE again if none comes within MODE_CONFIRM_S.

    An ACK is not enough: ArduPilot resets GUIDED to STABILIZE at "ArduPilot Ready", 1-2 s after its first HEARTBEAT.
    """

    since_s: float | None = None
    attempts: int = 1


class CommandPlans:
    """The command-plan half of MavlinkVehicle: a queue of steps that poll() advances (send, await ACK, retry).

    A mixin: it uses the adapter's profile, connection (_mav), system/component ids, counters, stats, errors, mode,
    _engage flag, last HEARTBEAT time, position estimate and setpoint stream (_stream, _stream_since, _set_stream,
    link_ok), which MavlinkVehicle sets up.
    """

    def _engage_steps(self) -> list:
        steps = [self._set_mode_step(), ConfirmModeStep()]
        return [PrestreamStep(self._prestream_s), *steps] if self.profile.prestream else steps

    def _set_mode_step(self) -> CommandStep:
        """DO_SET_MODE to the profile's guided mode (PX4: refusals retried while the setpoints stream)."""
        p2, p3 = self.profile.set_mode_params
        return CommandStep(mavlink.MAV_CMD_DO_SET_MODE,
                           (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), p2, p3, 0, 0, 0, 0),
                           retry_denied=self.profile.prestream)

    def _arm_command(self, arm: bool, force: bool = False) -> CommandStep:
        return CommandStep(mavlink.MAV_CMD_COMPONENT_ARM_DISARM,
                           (1.0 if arm else 0.0, FORCE_DISARM_MAGIC if force else 0.0, 0, 0, 0, 0, 0),
                           retry_temporarily_rejected=arm and self.profile.prearm_from_sys_status)

    def _start_plan(self, name: str, steps: list) -> None:
        """Run `steps` from the next poll, cancelling a different plan still under way."""
        if self._plan and self._plan_name == name:
            return  # already under way
        if self._plan:
            self.stats["plans_cancelled"] += 1
        self._plan, self._plan_name = deque(steps), name

    def _auto_engage(self, now: float) -> None:
        """Back into the guided mode when we want it and it is not (first setpoints, after a link loss)."""
        if (self._engage and not self._plan and self.mode is not None and self.mode != self.profile.guided_mode
                and self.link_ok(now) and now >= self._next_engage_s):
            self._next_engage_s = now + ENGAGE_RETRY_PERIOD_S
            self.stats["engage_requests"] += 1
            self._start_plan("engage", self._engage_steps())

    def _advance_plan(self, now: float) -> None:
        while self._plan:
            step = self._plan[0]
            if isinstance(step, CallStep):
                step.fn()
            elif isinstance(step, UntilStep):
                if not step.ready():
                    return
            elif isinstance(step, ConfirmModeStep):
                if step.since_s is None:
                    step.since_s = now
                if not (self.mode == self.profile.guided_mode and self._last_heartbeat_rx > step.since_s):
                    if now - step.since_s < MODE_CONFIRM_S:
                        return
                    if step.attempts >= MAX_ATTEMPTS:
                        self._fail(f"MAV_CMD_DO_SET_MODE: HEARTBEAT still shows custom_mode {self.mode} after "
                                   f"{step.attempts} accepted requests for {self.profile.guided_mode}")
                        return
                    self.stats["mode_reasserted"] += 1
                    step.attempts, step.since_s = step.attempts + 1, None
                    self._plan.appendleft(self._set_mode_step())
                    continue
            elif isinstance(step, PrestreamStep):
                if self._stream is None:
                    self._set_stream("velocity", np.zeros(3), 0.0)
                if now - self._stream_since < step.seconds:
                    return
            elif not step.done:
                if step.denied_deadline_s is None and (step.retry_denied or step.retry_temporarily_rejected):
                    step.denied_deadline_s = now + DENIED_RETRY_WINDOW_S
                if now >= step.next_send_s:
                    self._send_command(step, now)
                elif now > step.ack_deadline_s:
                    if step.attempts >= MAX_ATTEMPTS:
                        self._fail(f"{step.name}: no COMMAND_ACK after {step.attempts} attempts")
                    else:
                        self._send_command(step, now)
                return
            self._plan.popleft()
        self._plan_name = ""

    def _send_command(self, step: CommandStep, now: float) -> None:
        self._mav.command_long_send(self.system_id, self.component_id, step.command, min(step.attempts, 255),
                                    *step.params)
        step.attempts += 1
        step.next_send_s, step.ack_deadline_s = math.inf, now + ACK_TIMEOUT_S
        self.counters.sent += 1

    def _on_ack(self, msg, now: float) -> None:
        step = self._plan[0] if self._plan else None
        if not isinstance(step, CommandStep) or step.done or msg.command != step.command or step.attempts == 0:
            self.stats["stray_acks"] += 1
            return
        result = int(msg.result)
        if result == mavlink.MAV_RESULT_ACCEPTED:
            step.done = True  # a DO_SET_MODE is confirmed by the HEARTBEAT (ConfirmModeStep), not by its ACK
        elif result == mavlink.MAV_RESULT_IN_PROGRESS:
            step.ack_deadline_s = now + ACK_TIMEOUT_S
        elif (step.retry_denied and result in (mavlink.MAV_RESULT_DENIED, mavlink.MAV_RESULT_TEMPORARILY_REJECTED)
              and now < step.denied_deadline_s):
            self.stats["denied_retries"] += 1  # PX4 wants more streamed setpoints: keep streaming, ask again
            step.attempts, step.next_send_s, step.ack_deadline_s = 0, now + DENIED_RETRY_PERIOD_S, math.inf
        elif (step.retry_temporarily_rejected and result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
              and now < step.denied_deadline_s):
            self.stats["arm_retries"] += 1  # PX4: "not yet"; its reason comes as a STATUSTEXT (status_reason)
            step.attempts, step.next_send_s, step.ack_deadline_s = 0, now + DENIED_RETRY_PERIOD_S, math.inf
        else:
            text = self.estimate.prearm_text if step.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM else ""
            self._fail(f"{step.name} refused: {RESULT_NAMES.get(result, result)}" + (f" ({text})" if text else ""))

    def _fail(self, message: str) -> None:
        error = MavlinkCommandError(message)
        self.errors.append(error)
        log.warning("%s: %s", self.url, message)
        if self._plan_name in ("arm", "takeoff"):
            self._engage = False  # a refused arm or take-off is not retried behind the caller's back
        self._plan.clear()
        self._plan_name = ""
