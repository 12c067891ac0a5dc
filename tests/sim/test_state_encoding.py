"""The world's batches and truth written from arrays are the bytes transport.messages.encode gives for the same
structs: every float's bits (NaN, -0.0, subnormal, huge), bools, ids and steps across MessagePack's int sizes."""

import numpy as np
import pytest

import sim.state_encoding as state_encoding
from sim.state_encoding import STATE_FLOATS, TruthEncoder, VehicleBatchEncoder
from transport.messages import SenseMsg, TruthMsg, VehicleBatchMsg, VehicleStateMsg, encode

STEPS = (0, 127, 128, 255, 256, 65535, 65536)  # each side of every size of MessagePack's unsigned ints


def _floats(rng: np.random.Generator, shape: tuple[int, ...]) -> np.ndarray:
    values = rng.normal(size=shape) * 10.0 ** rng.integers(-310, 6, size=shape)  # down to subnormals
    flat = values.reshape(-1)
    flat[:4] = (-0.0, np.nan, 1e6, -5e-324)
    return values


def _struct_batch(first, last, step, time_s, floats, bools, neighbours, bearings, ranges) -> bytes:
    states = [VehicleStateMsg(agent=first + r, step=step, time_s=time_s, position_m=floats[r, 0:3].tolist(),
                              velocity_world_mps=floats[r, 3:6].tolist(), quaternion_wxyz=floats[r, 6:10].tolist(),
                              angular_velocity_body_rps=floats[r, 10:13].tolist(),
                              specific_force_body_mps2=floats[r, 13:16].tolist(), armed=bool(bools[r, 0]),
                              landed=bool(bools[r, 1]), holding=bool(bools[r, 2]))
              for r in range(last - first + 1)]
    senses, row = [], 0
    for r in range(last - first + 1) if neighbours is not None else ():
        mine = neighbours[first + r]
        senses.append(SenseMsg(agent=first + r, step=step, time_s=time_s, measurements=list(zip(
            mine, bearings[row:row + len(mine)].tolist(), ranges[row:row + len(mine)].tolist()))))
        row += len(mine)
    return encode(VehicleBatchMsg(first=first, last=last, step=step, time_s=time_s, states=states, senses=senses))


@pytest.mark.parametrize("with_senses", [True, False])
def test_a_batch_from_arrays_is_the_struct_s_bytes(with_senses):
    rng = np.random.default_rng(7)
    count, first, last = 400, 100, 290  # ids across 127/128 and 255/256
    neighbours = [sorted(map(int, rng.choice(count, size=rng.integers(0, 9), replace=False))) for _ in range(count)]
    encoder = VehicleBatchEncoder(first, last, neighbours if with_senses else None)
    rows = sum(len(n) for n in neighbours[first:last + 1])
    for step in STEPS:
        floats, bools = _floats(rng, (last - first + 1, STATE_FLOATS)), rng.random((last - first + 1, 3)) < 0.5
        bearings = _floats(rng, (rows, 3))
        ranges = np.where(rng.random(rows) < 0.5, np.nan, rng.random(rows) * 30.0)
        time_s = step * 0.05
        senses = (bearings, ranges) if with_senses else ()
        assert encoder.encode(step, time_s, floats, bools, *senses) == _struct_batch(
            first, last, step, time_s, floats, bools, neighbours if with_senses else None, bearings, ranges)


@pytest.mark.parametrize("closest_pair_m", [-1.0, 0.731])
def test_a_truth_from_arrays_is_the_struct_s_bytes(closest_pair_m):
    rng = np.random.default_rng(8)
    count = 300
    encoder = TruthEncoder(count)
    encoder.prepare(STEPS[-1])
    for step in STEPS:
        positions, velocities, quaternions = (_floats(rng, (count, 3)), _floats(rng, (count, 3)),
                                              _floats(rng, (count, 4)))
        holding = rng.random(count) < 0.3
        extra = {"closest_pair_m": closest_pair_m} if closest_pair_m >= 0 else {}
        assert encoder.encode(step, step * 0.05, positions, velocities, quaternions, holding, closest_pair_m) == encode(
            TruthMsg(step=step, time_s=step * 0.05, positions_m=positions.tolist(),
                     velocities_world_mps=velocities.tolist(), quaternions_wxyz=quaternions.tolist(),
                     holding=holding.tolist(), **extra))


def test_the_comparison_sees_floats_in_the_wrong_byte_order(monkeypatch):
    """Control: the same check against floats written little-endian fails."""
    monkeypatch.setattr(state_encoding, "WIRE_FLOAT", "<f8")
    rng = np.random.default_rng(9)
    positions = rng.normal(size=(5, 3))
    fast = TruthEncoder(5).encode(3, 0.15, positions, positions, rng.normal(size=(5, 4)), np.zeros(5, bool))
    slow = encode(TruthMsg(step=3, time_s=0.15, positions_m=positions.tolist(), velocities_world_mps=positions.tolist(),
                           quaternions_wxyz=[[0.0] * 4] * 5, holding=[False] * 5))
    assert fast != slow


def test_a_layout_refuses_a_schema_it_does_not_know():
    """A struct whose fields are not the ones a layout writes (a field added to the schema) is refused, not skipped."""
    fields = [f for f in VehicleStateMsg.__struct_fields__ if f != "v"]
    state_encoding._Layout(1).struct(VehicleStateMsg, fields)
    with pytest.raises(RuntimeError, match="VehicleStateMsg's fields changed"):
        state_encoding._Layout(1).struct(VehicleStateMsg, fields[:-1])
