"""The world's per-step VehicleBatchMsg and TruthMsg as MessagePack built from arrays: byte for byte what
transport.messages.encode gives for the same values, without a Python object per vehicle or measurement."""

from __future__ import annotations

import msgspec
import numpy as np

from transport.messages import SCHEMA_VERSION, SenseMsg, TruthMsg, VehicleBatchMsg, VehicleStateMsg

# Measured (issue 35, 1000 point vehicles in 10 batches, knn:6): building the VehicleStateMsg and SenseMsg structs,
# the measurement rows as lists and encoding them took 5-6 ms of the world's step, a third of it the cyclic
# collector walking the young objects; filling the same bytes from arrays takes 1.3 ms.

_FLOAT_MARKER = b"\xcb"  # msgspec writes every Python float as a MessagePack float 64 ...
WIRE_FLOAT = ">f8"        # ... in network byte order
_FALSE, _TRUE = 0xC2, 0xC3


def _packed(value) -> bytes:
    """msgspec's own MessagePack of one value (an int, a str, a float, an empty list): the layouts' constant parts."""
    return msgspec.msgpack.encode(value)


def _array_header(length: int) -> bytes:
    return _packed([None] * length)[:-length] if length else _packed([])


def _map_header(length: int) -> bytes:
    return _packed({k: None for k in range(length)})[:-2 * length]


class _Layout:
    """Constant bytes with holes: float 64 slots (filled big-endian), bool slots and the step's int, in order."""

    def __init__(self, step_size: int) -> None:
        self.step_size = step_size  # bytes of the step's MessagePack int (1 below 128, 2 below 256, 3 below 65536...)
        self._chunks: list[bytes] = []
        self._size = 0
        self._floats: list[tuple[int, int]] = []  # (offset of the 8 bytes, index into the step's float sources)
        self._bools: list[tuple[int, int]] = []   # (offset, index into the step's bool sources)
        self._steps: list[int] = []

    def const(self, data: bytes) -> None:
        self._chunks.append(data)
        self._size += len(data)

    def key(self, name: str) -> "_Layout":
        """A map key; the value follows (`layout.key("step").step()`)."""
        self.const(_packed(name))
        return self

    def float(self, source: int) -> None:
        self.const(_FLOAT_MARKER)
        self._floats.append((self._size, source))
        self.const(bytes(8))

    def bool(self, source: int) -> None:
        self._bools.append((self._size, source))
        self.const(bytes([_FALSE]))

    def step(self) -> None:
        self._steps.append(self._size)
        self.const(bytes(self.step_size))

    def struct(self, kind: type, fields: list[str]) -> None:
        """The map header of `kind` (its fields, in this order, are what follows): refuses a schema that changed."""
        names = ["v", *fields]
        if list(kind.__struct_fields__) != names:
            raise RuntimeError(f"{kind.__name__}'s fields changed: {kind.__struct_fields__}, this encoder knows {names}")
        self.const(_map_header(len(names)))
        self.key("v")
        self.const(_packed(SCHEMA_VERSION))

    def finish(self) -> "_Filled":
        return _Filled(self)


class _Filled:
    """A finished layout: per step, a copy of the template with the values written into it."""

    def __init__(self, layout: _Layout) -> None:
        self.step_size = layout.step_size
        self.template = np.frombuffer(b"".join(layout._chunks), dtype=np.uint8).copy()
        floats = np.array(layout._floats, dtype=np.int64).reshape(-1, 2)
        # Performance optimization: the float slots grouped by their offset modulo 8, so that each group is written
        # through one big-endian float view of the message (8 bytes a slot), not byte by byte (a tenth of the time)
        self.float_groups = []
        for residue in range(8):
            mine = floats[floats[:, 0] % 8 == residue]
            if len(mine):
                self.float_groups.append((residue, (mine[:, 0] - residue) // 8, mine[:, 1]))
        bools = np.array(layout._bools, dtype=np.int64).reshape(-1, 2)
        self.bool_offsets, self.bool_sources = bools[:, 0], bools[:, 1]
        steps = np.array(layout._steps, dtype=np.int64)
        self.step_bytes = (steps[:, None] + np.arange(self.step_size)).ravel()

    def fill(self, step: int, floats: np.ndarray, bools: np.ndarray) -> bytes:
        out = self.template.copy()
        size = len(out)
        for residue, slots, sources in self.float_groups:
            out[residue:residue + 8 * ((size - residue) // 8)].view(WIRE_FLOAT)[slots] = np.take(floats, sources)
        out[self.bool_offsets] = np.where(np.take(bools, self.bool_sources), _TRUE, _FALSE)
        out[self.step_bytes] = np.tile(np.frombuffer(_packed(step), dtype=np.uint8), len(self.step_bytes) // self.step_size)
        return out.tobytes()


def _step_size(step: int) -> int:
    return len(_packed(step))


def step_sizes(last_step: int) -> set[int]:
    """The sizes of the MessagePack ints of steps 0..last_step (MessagePack's int forms start at these values)."""
    return {_step_size(step) for step in (0, 128, 256, 65536, 2 ** 32) if step <= last_step}


# the per-vehicle float columns of the states, in VehicleStateMsg's order
STATE_FLOATS = 16  # position 3, velocity 3, quaternion 4, angular velocity 3, specific force 3
STATE_BOOLS = 3    # armed, landed, holding


class VehicleBatchEncoder:
    """`VehicleBatchMsg(first, last, step, time_s, states, senses)` of vehicles first..last, each state's
    vehicle_time_s -1, each sense its graph measurements only (no proximity, target or autopilot stamp).

    `neighbours[i]`: the ids vehicle i measures, in its measurements' order (None: no senses, as with cameras).
    """

    def __init__(self, first: int, last: int, neighbours: list[list[int]] | None) -> None:
        self.first, self.last = first, last
        self.neighbours = None if neighbours is None else [list(map(int, n)) for n in neighbours[first:last + 1]]
        self.edge_count = 0 if self.neighbours is None else sum(map(len, self.neighbours))
        self._layouts: dict[int, _Filled] = {}

    def _layout(self, step_size: int) -> _Filled:
        """Float sources: [time_s, then each vehicle's 16 state floats, then each measurement's bearing and range];
        bool sources: each vehicle's armed, landed, holding."""
        count = self.last - self.first + 1
        edges0 = 1 + STATE_FLOATS * count
        out = _Layout(step_size)
        out.struct(VehicleBatchMsg, ["first", "last", "step", "time_s", "states", "senses"])
        out.key("first").const(_packed(self.first))
        out.key("last").const(_packed(self.last))
        out.key("step").step()
        out.key("time_s").float(0)
        out.key("states").const(_array_header(count))
        for row in range(count):
            column = 1 + STATE_FLOATS * row
            out.struct(VehicleStateMsg, ["agent", "step", "time_s", "position_m", "velocity_world_mps",
                                         "quaternion_wxyz", "angular_velocity_body_rps", "specific_force_body_mps2",
                                         "armed", "landed", "holding", "vehicle_time_s"])
            out.key("agent").const(_packed(self.first + row))
            out.key("step").step()
            out.key("time_s").float(0)
            for name, width in (("position_m", 3), ("velocity_world_mps", 3), ("quaternion_wxyz", 4),
                                ("angular_velocity_body_rps", 3), ("specific_force_body_mps2", 3)):
                out.key(name).const(_array_header(width))
                for _ in range(width):
                    out.float(column)
                    column += 1
            for k, name in enumerate(("armed", "landed", "holding")):
                out.key(name).bool(STATE_BOOLS * row + k)
            out.key("vehicle_time_s").const(_packed(-1.0))
        out.key("senses")
        if self.neighbours is None:
            out.const(_array_header(0))
            return out.finish()
        out.const(_array_header(count))
        edge = 0
        for row, neighbours in enumerate(self.neighbours):
            out.struct(SenseMsg, ["agent", "step", "time_s", "measurements", "proximity", "target_k",
                                  "target_bearing_body", "target_range_m", "vehicle_time_s"])
            out.key("agent").const(_packed(self.first + row))
            out.key("step").step()
            out.key("time_s").float(0)
            out.key("measurements").const(_array_header(len(neighbours)))
            for j in neighbours:  # RelativeMeasurement, array_like: [neighbour, [bx, by, bz], range_m]
                out.const(_array_header(3) + _packed(j) + _array_header(3))
                for k in range(4):
                    out.float(edges0 + 4 * edge + k)
                edge += 1
            out.key("proximity").const(_packed([]))
            out.key("target_k").const(_packed(-1))
            out.key("target_bearing_body").const(_packed([]))
            out.key("target_range_m").const(_packed(float("nan")))
            out.key("vehicle_time_s").const(_packed(-1.0))
        return out.finish()

    def prepare(self, last_step: int) -> None:
        """Make the layouts of steps 0..last_step now (a world's start-up), not at the first step of each size."""
        for size in step_sizes(last_step):
            self._layouts.setdefault(size, self._layout(size))

    def encode(self, step: int, time_s: float, state_floats: np.ndarray, state_bools: np.ndarray,
               bearings_body: np.ndarray | None = None, ranges_m: np.ndarray | None = None) -> bytes:
        """state_floats (M, 16), state_bools (M, 3) of vehicles first..last; bearings_body (E, 3) and ranges_m (E,)
        of their measurements in order (observer first..last, each in its neighbours' order)."""
        size = _step_size(step)
        layout = self._layouts.get(size)
        if layout is None:
            layout = self._layouts[size] = self._layout(size)
        parts = [np.array([time_s], dtype=float), state_floats.ravel()]
        if self.neighbours is not None:
            parts.append(np.column_stack((bearings_body, ranges_m)).ravel())
        return layout.fill(step, np.concatenate(parts), state_bools.ravel())


class TruthEncoder:
    """`TruthMsg(step, time_s, positions_m, velocities_world_mps, quaternions_wxyz, holding, closest_pair_m)` of N
    vehicles, without a target."""

    def __init__(self, count: int) -> None:
        self.count = count
        self._layouts: dict[int, _Filled] = {}

    def _layout(self, step_size: int) -> _Filled:
        """Float sources: [time_s, closest_pair_m, positions (N, 3), velocities (N, 3), quaternions (N, 4)]."""
        n = self.count
        out = _Layout(step_size)
        out.struct(TruthMsg, ["step", "time_s", "positions_m", "velocities_world_mps", "quaternions_wxyz", "holding",
                              "target_m", "target_k", "closest_pair_m"])
        out.key("step").step()
        out.key("time_s").float(0)
        column = 2
        for name, width in (("positions_m", 3), ("velocities_world_mps", 3), ("quaternions_wxyz", 4)):
            out.key(name).const(_array_header(n))
            for _ in range(n):
                out.const(_array_header(width))
                for _ in range(width):
                    out.float(column)
                    column += 1
        out.key("holding").const(_array_header(n))
        for i in range(n):
            out.bool(i)
        out.key("target_m").const(_packed([]))
        out.key("target_k").const(_packed(-1))
        out.key("closest_pair_m").float(1)
        return out.finish()

    def prepare(self, last_step: int) -> None:
        """Make the layouts of steps 0..last_step now (a world's start-up), not at the first step of each size."""
        for size in step_sizes(last_step):
            self._layouts.setdefault(size, self._layout(size))

    def encode(self, step: int, time_s: float, positions_m: np.ndarray, velocities_world_mps: np.ndarray,
               quaternions_wxyz: np.ndarray, holding: np.ndarray, closest_pair_m: float = -1.0) -> bytes:
        size = _step_size(step)
        layout = self._layouts.get(size)
        if layout is None:
            layout = self._layouts[size] = self._layout(size)
        floats = np.concatenate((np.array([time_s, closest_pair_m], dtype=float), positions_m.ravel(),
                                 velocities_world_mps.ravel(), quaternions_wxyz.ravel()))
        return layout.fill(step, floats, holding)
