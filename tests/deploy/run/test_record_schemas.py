"""The recorder without processes: schemas jsonschema accepts, NaN ranges as null, and the run's clock in log times."""

import json
import math
import time

import jsonschema
import msgspec
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer

from deploy.run.recorder import _BATCH_TYPES, _TYPES, Recorder, json_schema
from tests.deploy.mcap_schemas import assert_log_validates
from transport.messages import (ClockTick, CommandBatchMsg, CommandMsg, OpsMsg, RelativeMeasurement, SenseMsg,
                                SharedBearing, ShareMsg, encode)

PREFIX = "zf/unit"


def _sense(step: int, time_s: float) -> SenseMsg:
    return SenseMsg(agent=1, step=step, time_s=time_s, measurements=[
        RelativeMeasurement(neighbour=0, bearing_body=(1.0, 0.0, 0.0)),  # range not measured: NaN, JSON null
        RelativeMeasurement(neighbour=2, bearing_body=(0.0, 1.0, 0.0), range_m=2.5)])


def _share(step: int, time_s: float) -> ShareMsg:
    return ShareMsg(agent=1, step=step, seq=step, time_s=time_s,
                    bearings=[SharedBearing(neighbour=0, bearing_world=(0.0, 0.0, 1.0))])


LATENCIES_S = (0.005, 0.001, 0.003)  # of steps 0, 1, 2 (stamped 0, 50, 100 ms on the sender's clock)


def _write(path, lockstep: bool, epoch_s: float = 100.0) -> None:
    """Three steps of traffic, each received LATENCIES_S after its stamp (monotonic epoch_s = the senders' 0)."""
    recorder = Recorder(path, lockstep=lockstep)
    for step, latency_s in enumerate(LATENCIES_S):
        t = 0.05 * step
        received_s = epoch_s + t + latency_s
        recorder.record(f"{PREFIX}/world/clock", encode(ClockTick(step=step, time_s=t, dt_s=0.05)), received_s)
        recorder.record(f"{PREFIX}/vehicle/1/sense", encode(_sense(step, t)), received_s)
        recorder.record(f"{PREFIX}/agent/1/share", encode(_share(step, t)), received_s + 0.001)
        commands = [CommandMsg(agent=0, step=step, time_s=t), CommandMsg(agent=1, step=step, time_s=t)]
        recorder.record(f"{PREFIX}/batch/0-1/cmd", encode(CommandBatchMsg(first=0, last=1, commands=commands)),
                        received_s + 0.002)
    recorder.record(f"{PREFIX}/vehicle/0/cmd", encode(CommandMsg(agent=0, step=0, time_s=0.0)),
                    epoch_s + 0.5)  # late: step 0's command after step 2 began
    recorder.record(f"{PREFIX}/ops/stop", encode(OpsMsg(verb="stop")), epoch_s + 1.0)  # no stamp of its own
    recorder.close()


def _times(path) -> dict[str, list[tuple[int, int]]]:
    out: dict[str, list[tuple[int, int]]] = {}
    with open(path, "rb") as f:
        for _, channel, message in make_reader(f).iter_messages(log_time_order=False):
            out.setdefault(channel.topic.removeprefix(PREFIX + "/"), []).append((message.log_time, message.publish_time))
    return out


@pytest.mark.parametrize("kind", sorted({*_TYPES.values(), *_BATCH_TYPES.values()}, key=lambda k: k.__name__))
def test_every_recorded_schema_is_an_object_at_its_root_and_a_valid_json_schema(kind):
    schema = json_schema(kind)
    assert schema["type"] == "object" and schema["properties"] and schema["title"] == kind.__name__
    jsonschema.Draft202012Validator.check_schema(schema)
    json.dumps(schema, allow_nan=False)  # plain JSON: a NaN default is written null


def test_a_nan_range_is_null_in_the_record_and_valid_against_its_schema(tmp_path):
    _write(tmp_path / "log.mcap", lockstep=True)
    check = assert_log_validates(tmp_path, keep=("sense", "share"))
    sense = check.payloads[f"{PREFIX}/vehicle/1/sense"][0]
    assert sense["measurements"][0][2] is None and sense["measurements"][1][2] == 2.5
    assert check.payloads[f"{PREFIX}/agent/1/share"][0]["bearings"][0][2] is None
    # a null where a bounded number belongs still fails: the schema is not loosened beyond NaN/inf fields
    bad = dict(sense, time_s=None)
    assert not jsonschema.Draft202012Validator(json_schema(SenseMsg)).is_valid(bad)
    assert not jsonschema.Draft202012Validator(json_schema(SenseMsg)).is_valid({"agent": 1})  # $refs resolve


def test_lockstep_log_time_is_sim_time_and_publish_time_the_senders_stamp(tmp_path):
    _write(tmp_path / "log.mcap", lockstep=True)
    times = _times(tmp_path / "log.mcap")
    steps_ns = [0, 50_000_000, 100_000_000]
    for topic in ("world/clock", "vehicle/1/sense", "agent/1/share", "batch/0-1/cmd"):
        assert times[topic] == [(t, t) for t in steps_ns], topic  # receipt times (100 s on) play no part
    assert times["vehicle/0/cmd"] == [(steps_ns[-1], 0)]  # received in step 2, stamped in step 0
    assert times["ops/stop"] == [(steps_ns[-1], steps_ns[-1])]  # no stamp: the newest world/clock time


def test_realtime_log_time_is_receipt_wall_time_and_publish_time_the_stamp_on_that_clock(tmp_path):
    epoch_s = time.monotonic()
    wall_minus_monotonic_ns = time.time_ns() - time.monotonic_ns()
    _write(tmp_path / "log.mcap", lockstep=False, epoch_s=epoch_s)
    times = _times(tmp_path / "log.mcap")
    sense = times["vehicle/1/sense"]
    receipts_ns = [round((epoch_s + 0.05 * k + latency) * 1e9) + wall_minus_monotonic_ns
                   for k, latency in enumerate(LATENCIES_S)]
    assert [log for log, _ in sense] == pytest.approx(receipts_ns, abs=5e6)  # Unix ns (to the clocks' reading)
    # the stamp moved onto the wall clock by the fastest delivery seen so far: 5 ms (step 0), then 1 ms
    # (the senders' 0 is then the first receipt less 5 ms, and from step 1 on less 1 ms)
    assert [p - sense[0][0] for _, p in sense] == pytest.approx([0, 46_000_000, 96_000_000], abs=1000)
    assert [log - p for log, p in sense] == pytest.approx([0, 0, 2_000_000], abs=1000)  # 3 ms, 2 over the best
    stop_log, stop_publish = times["ops/stop"][0]
    assert stop_log == stop_publish and math.isclose(stop_log - receipts_ns[0], 1e9 - 5e6, abs_tol=5e6)


def _log_with_schema(path, schema: dict, message) -> None:
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        schema_id = writer.register_schema("zenflock.SenseMsg", "jsonschema", json.dumps(schema).encode())
        channel = writer.register_channel(f"{PREFIX}/vehicle/1/sense", "json", schema_id)
        writer.add_message(channel, log_time=0, data=msgspec.json.encode(message), publish_time=0)
        writer.finish()


def test_the_check_catches_what_the_recorder_used_to_write(tmp_path):
    """The control experiment kept: msgspec's schema as it comes (a $ref root, number-only ranges) fails the check."""
    _log_with_schema(tmp_path / "log.mcap", msgspec.json.schema(SenseMsg), _sense(0, 0.0))
    with pytest.raises(AssertionError, match="schema root is not an object"):
        assert_log_validates(tmp_path)
    defs = msgspec.json.schema(SenseMsg)["$defs"]
    _log_with_schema(tmp_path / "log.mcap", {**defs["SenseMsg"], "$defs": defs}, _sense(0, 0.0))
    with pytest.raises(AssertionError, match=r"1 of 1 messages fail their schema.*None is not of type 'number'"):
        assert_log_validates(tmp_path)
