"""One carrying robot's loop: relay the brain's command for each world step, stopping the robot when it goes stale."""

from __future__ import annotations

import asyncio

import msgspec

from control.transport_velocity import InputWatchdog
from transport.carry_messages import ManipulatorCmdMsg, TransportStateMsg
from transport.session import Transport

BRAIN_WAIT_S = 0.2  # lockstep: how long to wait for the brain's command of the current step


async def run_carry_agent(t: Transport, index: int, prefix: str) -> None:
    """Until ops/stop: per world state, the brain's latest command to vehicle/<index>/transport_cmd (§4.4.1 stop)."""
    enc, dec = msgspec.msgpack.encode, msgspec.msgpack.decode
    state_in = t.subscribe(f"{prefix}/world/transport_state", maxlen=4)
    brain_in = t.subscribe(f"{prefix}/agent/{index}/transport_cmd", maxlen=16)
    stop_in = t.subscribe(f"{prefix}/ops/stop", maxlen=1)
    out_pub = t.publisher(f"{prefix}/vehicle/{index}/transport_cmd")
    watchdog, last = InputWatchdog(), None
    while not stop_in.drain():
        items = await state_in.wait(1.0)
        if not items:
            continue
        st = dec(items[-1].payload, type=TransportStateMsg)
        deadline = asyncio.get_running_loop().time() + BRAIN_WAIT_S
        received = brain_in.drain()
        while True:  # lockstep: wait briefly for the brain's command for this step
            for item in received:
                last = dec(item.payload, type=ManipulatorCmdMsg)
            remaining = deadline - asyncio.get_running_loop().time()
            if (last is not None and last.step >= st.step) or remaining <= 0:
                break
            received = await brain_in.wait(remaining)
        if last is None:
            continue
        fresh = watchdog.fresh(st.time_s, [last.time_s])  # §4.4.1: a stale brain command stops this robot
        out_pub.put(enc(ManipulatorCmdMsg(
            agent=index, step=st.step, time_s=st.time_s,
            base_velocity_body=last.base_velocity_body if fresh else [0.0, 0.0, 0.0],
            arm_target_in_base_m=last.arm_target_in_base_m, close_gripper=last.close_gripper,
            stopped=last.stopped or not fresh, transport_time_s=last.transport_time_s)))
