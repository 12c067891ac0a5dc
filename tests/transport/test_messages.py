"""Message codec: round trips, schema version, non-finite and out-of-range values rejected with the field named."""

import math

import msgspec
import pytest

from transport.messages import (SCHEMA_VERSION, ClockTick, CommandMsg, DecodeError, RejectedMessage, SharedBearing,
                                ShareMsg, decode, encode)


def share(**kw):
    base = dict(agent=1, step=2, seq=3, time_s=0.1, bearings=[SharedBearing(neighbour=2, bearing_world=(1.0, 0.0, 0.0))])
    base.update(kw)
    return ShareMsg(**base)


def test_round_trip_keeps_every_field():
    msg = share(bearings=[SharedBearing(neighbour=2, bearing_world=(0.6, 0.8, 0.0), range_m=2.5)])
    assert decode(encode(msg), ShareMsg) == msg


def test_nan_range_means_not_measured_and_is_accepted():
    out = decode(encode(share()), ShareMsg)
    assert math.isnan(out.bearings[0].range_m)


@pytest.mark.parametrize("bad, field", [
    (dict(time_s=math.nan), "ShareMsg.time_s"),
    (dict(time_s=math.inf), "ShareMsg.time_s"),
    (dict(time_s=1e9), "ShareMsg.time_s"),
    (dict(agent=-1), "ShareMsg.agent"),
    (dict(bearings=[SharedBearing(neighbour=2, bearing_world=(math.nan, 0.0, 0.0))]), "ShareMsg.bearings[0]"),
])
def test_unusable_values_are_rejected_naming_the_field(bad, field):
    with pytest.raises(RejectedMessage, match=field.replace("[", r"\[").replace("]", r"\]")):
        decode(encode(share(**bad)), ShareMsg)


def test_agent_ids_beyond_the_swarm_are_rejected():
    with pytest.raises(RejectedMessage, match="agent"):
        decode(encode(share(agent=9)), ShareMsg, agent_count=7)


def test_wrong_schema_version_is_rejected():
    msg = ClockTick(step=1, time_s=0.05, dt_s=0.05)
    msg.v = SCHEMA_VERSION + 1
    with pytest.raises(RejectedMessage, match="schema version"):
        decode(encode(msg), ClockTick)


@pytest.mark.parametrize("payload", [b"", b"\x00", b"\xff" * 7, msgspec.msgpack.encode({"agent": "x"}),
                                     encode(ClockTick(step=1, time_s=0.0, dt_s=0.05))])
def test_garbage_and_wrong_types_raise_decode_error(payload):
    with pytest.raises(DecodeError):
        decode(payload, CommandMsg)
