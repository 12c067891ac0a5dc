"""50,000 hostile payloads per key type into the carrying run's receive paths: none crashes, each bad one is counted,
no NaN gets in.

The world's robot commands and ops (push, cut), the robots' and the brain's world states and the robots' brain
commands, each as tests/agent/test_fuzz_inputs.py does for the swarm: random bytes, non-finite and huge values,
wrong-length vectors, robot ids out of range or not the key's, wrong schema versions, and some good payloads, which
must still act.
"""

import asyncio
import math

import msgspec
import numpy as np
import pytest

from agent.carry_agent import relay, take_brain_command
from control.carry_velocity import InputWatchdog
from sim.carry_world import CarryWorld
from sim.carry_world_process import CarryWorldInputs, apply_commands, serve_carry_world
from transport.bridge import Inbox, Received
from transport.carry_messages import CarryStateMsg, CutMsg, ManipulatorCmdMsg, PushMsg, latest_state
from transport.keys import Keys
from transport.messages import SCHEMA_VERSION, Counters, decode, encode

N = 50_000
BAD_FLOATS = (math.nan, math.inf, -math.inf, 1e300, -1e12, 1.0000001e6)
KEYS = Keys("fuzz")


def errors(counters) -> int:
    return counters.decode_errors + counters.rejected


def raw(msg: msgspec.Struct, **changes) -> bytes:
    """msg on the wire with fields replaced by anything (wrong types, lengths, ids) the struct would not build."""
    fields = msgspec.structs.asdict(msg)
    fields.update(changes)
    return msgspec.msgpack.encode(fields)


def hostile(rng: np.random.Generator, good, make_bad, n: int = N) -> tuple[list[bytes], list[bool]]:
    """n payloads: every 10th good, 5 in 10 random bytes, 4 in 10 well-formed but bad; and which are good."""
    payloads, is_good = [], []
    for k in range(n):
        r = k % 10
        if r == 0:
            payloads.append(encode(good(k, rng)))
        elif r < 6:
            payloads.append(rng.bytes(int(rng.integers(0, 300))))
        else:
            payloads.append(make_bad(k, rng))
        is_good.append(r == 0)
    return payloads, is_good


def bad_float(rng) -> float:
    return float(rng.choice(BAD_FLOATS))


def good_cmd(agent: int, step: int, rng) -> ManipulatorCmdMsg:
    return ManipulatorCmdMsg(agent=agent, step=step, time_s=0.01 * step,
                             base_velocity_body=tuple(rng.uniform(-0.1, 0.1, 3).tolist()),
                             arm_target_in_base_m=(0.38, 0.0, 0.40), close_gripper=False, carry_time_s=None)


def bad_cmd(agent: int, step: int, k: int, rng) -> bytes:
    """A command for robot `agent` at `step` with one thing wrong (k picks which)."""
    msg = good_cmd(agent, step, rng)
    choice = k % 12
    if choice == 0:
        return raw(msg, base_velocity_body=[bad_float(rng), 0.0, 0.0])
    if choice == 1:
        return raw(msg, arm_target_in_base_m=[0.3, bad_float(rng), 0.4])
    if choice == 2:
        return raw(msg, time_s=bad_float(rng))
    if choice == 3:
        return raw(msg, carry_time_s=bad_float(rng))
    if choice == 4:
        return raw(msg, base_velocity_body=[0.1, 0.0])  # wrong length
    if choice == 5:
        return raw(msg, arm_target_in_base_m=[0.3, 0.0, 0.4, 1.0])
    if choice == 6:
        return raw(msg, agent=7)  # no such robot
    if choice == 7:
        return raw(msg, agent=(agent + 1) % 3)  # another robot's command on this robot's key
    if choice == 8:
        return raw(msg, v=SCHEMA_VERSION + 7)
    if choice == 9:
        return raw(msg, step=-1)
    if choice == 10:
        return raw(msg, base_velocity_body="fast")
    return msgspec.msgpack.encode([1, 2, 3])  # not a map


def good_state(k: int, rng) -> CarryStateMsg:
    poses = tuple(tuple(rng.uniform(-1, 1, 3).tolist()) for _ in range(3))
    return CarryStateMsg(step=k, time_s=0.01 * k, base_poses=poses,
                         base_stamps_s=(0.01 * k,) * 3, object_position_m=(0.0, 0.0, 0.4),
                         object_rpy_rad=(0.0, 0.0, 1.57), object_stamp_s=0.01 * k,
                         arm_ee_in_base_m=((0.38, 0.0, 0.4),) * 3, grippers_closed=True, operator_contact=False,
                         carry_time_s=None if k % 20 == 0 else 0.01 * k)


def bad_state(k: int, rng) -> bytes:
    msg = good_state(k, rng)
    choice = k % 9
    if choice == 0:
        return raw(msg, base_poses=[[0.0, bad_float(rng), 0.0], [0.0] * 3, [0.0] * 3])
    if choice == 1:
        return raw(msg, base_poses=[[0.0] * 3, [0.0] * 3])  # two bases
    if choice == 2:
        return raw(msg, base_stamps_s=[0.0, 0.0, bad_float(rng)])
    if choice == 3:
        return raw(msg, object_position_m=[0.0, 0.0])
    if choice == 4:
        return raw(msg, object_rpy_rad=[bad_float(rng), 0.0, 0.0])
    if choice == 5:
        return raw(msg, arm_ee_in_base_m=[[0.3, 0.0, bad_float(rng)]] * 3)
    if choice == 6:
        return raw(msg, carry_time_s=bad_float(rng))
    if choice == 7:
        return raw(msg, v=0)
    return raw(msg, grippers_closed="yes")


@pytest.fixture(scope="module")
def world():
    return CarryWorld()


def assert_world_finite(world: CarryWorld) -> None:
    truth = world.truth()
    for name in ("base_poses", "base_velocity_world", "object_position_m", "object_rpy_rad", "arm_ee_in_base_m"):
        assert np.all(np.isfinite(getattr(truth, name))), name
    assert np.all(np.isfinite(world.base_velocity_cmd_body())) and np.all(np.isfinite(world.data.ctrl))
    assert np.all(np.isfinite(world.data.xfrc_applied))


@pytest.mark.slow
def test_world_commands(world):
    world.reset()
    rng = np.random.default_rng(11)
    inputs = CarryWorldInputs()
    n_bad = n_good = taken = 0
    for robot in range(3):
        key = KEYS.carry_cmd(robot)
        payloads, is_good = hostile(rng, lambda k, rng: good_cmd(robot, 0, rng),
                                    lambda k, rng: bad_cmd(robot, 0, k, rng))
        for payload, good in zip(payloads, is_good):
            commands: dict[int, ManipulatorCmdMsg] = {}
            inputs.take_command(key, payload, 0, commands)
            assert set(commands) <= {robot}
            taken += len(commands)
        n_bad += is_good.count(False)
        n_good += is_good.count(True)
    assert errors(inputs.counters) == n_bad
    assert taken == n_good  # every good command is taken for its robot
    # a valid command for another step is no error, just not this step's
    commands = {}
    inputs.take_command(KEYS.carry_cmd(0), encode(good_cmd(0, 5, rng)), 0, commands)
    assert commands == {} and errors(inputs.counters) == n_bad


def test_good_commands_act_and_extremes_stay_finite(world):
    world.reset()
    rng = np.random.default_rng(12)
    inputs = CarryWorldInputs()
    commands: dict[int, ManipulatorCmdMsg] = {}
    for k in range(300):  # good commands among hostile ones, as one step's drain would see them
        robot = k % 3
        key = KEYS.carry_cmd(robot)
        inputs.take_command(key, bad_cmd(robot, 0, k, rng), 0, commands)
        inputs.take_command(key, rng.bytes(40), 0, commands)
    assert commands == {} and errors(inputs.counters) == 600
    for robot in range(3):
        cmd = ManipulatorCmdMsg(agent=robot, step=0, time_s=0.0, base_velocity_body=(0.05, 0.0, 0.0),
                                arm_target_in_base_m=tuple(world.params.arm_home_in_base().tolist()),
                                close_gripper=False, carry_time_s=1.5)
        inputs.take_command(KEYS.carry_cmd(robot), encode(cmd), 0, commands)
    start = world.truth().base_poses.copy()
    assert apply_commands(world, commands, world.truth(), None) == 1.5
    for _ in range(50):
        world.step(5)
    assert_world_finite(world)
    moved = np.linalg.norm(world.truth().base_poses[:, :2] - start[:, :2], axis=1)
    assert np.all(moved > 0.01)  # every robot drove on its good command
    # the bounds admit |x| <= 1e6: the drive and the arm servos' limits keep the physics finite even so
    for sign in (1.0, -1.0):
        extreme = {i: ManipulatorCmdMsg(agent=i, step=0, time_s=0.0, base_velocity_body=(sign * 1e6,) * 3,
                                        arm_target_in_base_m=(sign * 1e6,) * 3, close_gripper=True) for i in range(3)}
        for i, cmd in extreme.items():
            assert decode(encode(cmd), ManipulatorCmdMsg) == cmd
        apply_commands(world, extreme, world.truth(), None)
        world.step(50)
        assert_world_finite(world)


@pytest.mark.slow
def test_world_ops(world):
    world.reset()
    rng = np.random.default_rng(13)
    inputs = CarryWorldInputs()
    pushes = []
    original_push = world.push

    def counting_push(dx, dy, hold):
        pushes.append((dx, dy, hold))
        original_push(dx, dy, hold)

    world.push = counting_push
    try:
        truth = world.truth()

        def bad_push(k, rng):
            msg = PushMsg(dx_m=0.01, dy_m=0.0, hold_s=0.5)
            choice = k % 6
            if choice == 0:
                return raw(msg, dx_m=bad_float(rng))
            if choice == 1:
                return raw(msg, dy_m=bad_float(rng))
            if choice == 2:
                return raw(msg, hold_s=float(rng.choice([0.0, -1.0, math.nan, math.inf])))
            if choice == 3:
                return raw(msg, v=SCHEMA_VERSION + 1)
            if choice == 4:
                return raw(msg, dx_m="far")
            return b""  # an empty push

        def bad_cut(k, rng):
            msg = CutMsg(base=1, duration_s=1.0)
            choice = k % 6
            if choice == 0:
                return raw(msg, base=int(rng.choice([3, 7, -1, 1 << 40])))
            if choice == 1:
                return raw(msg, duration_s=float(rng.choice([0.0, -2.0, math.nan, math.inf, 1e9])))
            if choice == 2:
                return raw(msg, base=1.5)
            if choice == 3:
                return raw(msg, v=SCHEMA_VERSION + 1)
            if choice == 4:
                return msgspec.msgpack.encode({"duration_s": 1.0})  # no base
            return b"\xc1"  # a byte MessagePack never uses

        push_payloads, push_good = hostile(rng, lambda k, rng: PushMsg(dx_m=float(rng.uniform(-0.05, 0.05)),
                                                                       hold_s=0.5), bad_push)
        cut_payloads, cut_good = hostile(rng, lambda k, rng: CutMsg(base=k % 3, duration_s=1.0), bad_cut)
        cuts = 0
        for (push, p_ok), (cut, c_ok) in zip(zip(push_payloads, push_good), zip(cut_payloads, cut_good)):
            inputs.take_ops(world, KEYS.ops("push"), push, truth)
            before = (inputs.cut_base, inputs.cut_until_s)
            inputs.cut_base, inputs.cut_until_s = -1, -1.0
            inputs.take_ops(world, KEYS.ops("cut"), cut, truth)
            cuts += inputs.cut_base != -1
            if inputs.cut_base == -1:
                inputs.cut_base, inputs.cut_until_s = before
            assert inputs.cut_base in (-1, 0, 1, 2) and math.isfinite(inputs.cut_until_s)
            inputs.take_ops(world, KEYS.ops("unknown"), cut, truth)  # not the world's verb: ignored
        n_bad = push_good.count(False) + cut_good.count(False)
        assert errors(inputs.counters) == n_bad
        assert len(pushes) == push_good.count(True) and cuts == cut_good.count(True)
        assert all(math.isfinite(x) for p in pushes for x in p)
        assert not inputs.stop
        poses, stamps = inputs.mocap(truth)
        assert np.all(np.isfinite(poses)) and np.all(np.isfinite(stamps))
        world.step(100)
        assert_world_finite(world)
        inputs.take_ops(world, KEYS.ops("stop"), b"", truth)
        assert inputs.stop
    finally:
        del world.push


@pytest.mark.slow
def test_states_into_robots_brain_and_supervisor():
    """latest_state is how a robot and the brain read world states; the supervisor uses the same decode."""
    rng = np.random.default_rng(14)
    counters = Counters()
    payloads, is_good = hostile(rng, good_state, bad_state)
    seen = 0
    for start in range(0, N, 4):  # the state inbox holds 4: drained as the loops do
        batch = payloads[start:start + 4]
        st = latest_state(batch, counters)
        good = [k for k, ok in enumerate(is_good[start:start + 4]) if ok]
        if not good:
            assert st is None
            continue
        seen += 1
        assert st.step == start + good[-1]
        for name in ("base_poses", "base_stamps_s", "object_position_m", "object_rpy_rad", "arm_ee_in_base_m"):
            assert np.all(np.isfinite(np.asarray(getattr(st, name)))) and np.shape(getattr(st, name))[-1] == 3
        assert np.asarray(st.base_poses).shape == (3, 3)
    assert errors(counters) == is_good.count(False)
    assert seen == is_good.count(True)


@pytest.mark.slow
def test_brain_commands_into_a_robot_and_on_to_the_world(world):
    rng = np.random.default_rng(15)
    counters, inputs, watchdog = Counters(), CarryWorldInputs(), InputWatchdog()
    index = 1
    payloads, is_good = hostile(rng, lambda k, rng: good_cmd(index, k, rng),
                                lambda k, rng: bad_cmd(index, k, k, rng))
    relayed = 0
    for k, (payload, good) in enumerate(zip(payloads, is_good)):
        cmd = take_brain_command(KEYS.carry_brain_cmd(index), payload, index, counters)
        assert (cmd is not None) == good
        if cmd is None:
            continue
        st = decode(encode(good_state(k, rng)), CarryStateMsg)
        out = relay(st, cmd, index, watchdog)
        commands: dict[int, ManipulatorCmdMsg] = {}
        inputs.take_command(KEYS.carry_cmd(index), encode(out), k, commands)
        assert list(commands) == [index] and commands[index].base_velocity_body == cmd.base_velocity_body
        relayed += 1
    assert errors(counters) == is_good.count(False) and errors(inputs.counters) == 0
    assert relayed == is_good.count(True)


def test_wire_is_what_the_unbounded_structs_sent():
    """Payloads laid out as the carry processes sent them before the bounds (plain lists, v = 1) still decode
    (the field names are today's: transport_time_s became carry_time_s with the keys)."""
    old = {"v": 1, "agent": 2, "step": 3, "time_s": 0.03, "base_velocity_body": [0.1, 0.0, 0.0],
           "arm_target_in_base_m": [0.38, 0.0, 0.4], "close_gripper": True, "stopped": False,
           "carry_time_s": None}
    cmd = decode(msgspec.msgpack.encode(old), ManipulatorCmdMsg)
    assert cmd.agent == 2 and cmd.base_velocity_body == (0.1, 0.0, 0.0)
    assert msgspec.msgpack.decode(encode(cmd)) == {**old, "base_velocity_body": [0.1, 0.0, 0.0]}
    assert decode(msgspec.msgpack.encode({"v": 1, "dx_m": 0.05}), PushMsg) == PushMsg(dx_m=0.05)
    assert decode(msgspec.msgpack.encode({"v": 1, "base": 0, "duration_s": 1}), CutMsg) == CutMsg(base=0,
                                                                                                 duration_s=1.0)


class _Publisher:
    def __init__(self, on_put) -> None:
        self.put = on_put


class _FakeTransport:
    """What serve_carry_world uses of a Transport, in-process: each state it publishes gets the robots'
    commands for that step back, mixed with hostile commands and ops, until `steps` states went out."""

    def __init__(self, rng, steps: int) -> None:
        self.rng, self.steps, self.n_bad, self.states = rng, steps, 0, []
        self.inboxes: dict[str, Inbox] = {}

    def subscribe(self, key_expr, *, maxlen, wakeup):
        inbox = self.inboxes[key_expr] = Inbox(asyncio.get_running_loop(), maxlen, wakeup)
        return inbox

    def publisher(self, key):
        return _Publisher(self._on_state)

    def _on_state(self, payload: bytes) -> None:
        st = decode(payload, CarryStateMsg)  # the world's own states pass the strict decode
        self.states.append(st)
        cmd_in, ops_in = self.inboxes[KEYS.carry_cmd("*")], self.inboxes[KEYS.ops("*")]
        if st.step == self.steps - 1:
            ops_in.push(Received(KEYS.ops("stop"), b"", 0.0))
            return
        rng = self.rng
        for k in range(20):  # the inboxes hold 64: fewer than that per step, so none is evicted uncounted
            robot = k % 3
            cmd_in.push(Received(KEYS.carry_cmd(robot), bad_cmd(robot, st.step, k, rng), 0.0))
            cmd_in.push(Received(KEYS.carry_cmd(robot), rng.bytes(30), 0.0))
            ops_in.push(Received(KEYS.ops('push' if k % 2 else 'cut'),
                                 raw(PushMsg(dx_m=0.01), dx_m=math.nan) if k % 2 else raw(CutMsg(base=0, duration_s=1),
                                                                                        base=5), 0.0))
            self.n_bad += 3
        for robot in range(3):
            cmd = ManipulatorCmdMsg(agent=robot, step=st.step, time_s=st.time_s, base_velocity_body=(0.05, 0.0, 0.0),
                                    arm_target_in_base_m=(0.38, 0.0, 0.40), close_gripper=False,
                                    carry_time_s=0.01 * st.step)
            cmd_in.push(Received(KEYS.carry_cmd(robot), encode(cmd), 0.0))


def test_serve_carry_world_counts_and_returns_them():
    rng = np.random.default_rng(16)
    fake = _FakeTransport(rng, steps=40)
    world = CarryWorld()
    start = world.truth().base_poses.copy()
    log = asyncio.run(serve_carry_world(fake, KEYS, world, command_deadline_s=5.0))
    assert log["decode_errors"] + log["rejected"] == fake.n_bad > 0
    assert log["decode_errors"] > 0 and log["rejected"] > 0
    assert list(log["step"]) == list(range(40)) and len(fake.states) == 40
    assert fake.states[-1].carry_time_s == pytest.approx(0.01 * 38)  # the good commands acted
    assert np.all(np.isfinite(log["bases"])) and np.all(np.isfinite(log["obj"]))
    assert np.all(np.linalg.norm(log["bases"][-1][:, :2] - start[:, :2], axis=1) > 0.005)
    assert_world_finite(world)


def test_run_reports_each_process_counts(tmp_path):
    from deploy.carry.processes import wire_counts

    (tmp_path / "wire_world_None.json").write_text('{"decode_errors": 2, "rejected": 5}\n')
    (tmp_path / "wire_agent0_None.json").write_text('{"decode_errors": 0, "rejected": 1}\n')
    counts = wire_counts(tmp_path, [None], roles=("world", "agent0", "agent1"))
    assert counts == {"world": {"decode_errors": 2, "rejected": 5}, "agent0": {"decode_errors": 0, "rejected": 1},
                      "agent1": None}  # agent1 was stopped before it reported
