"""The world's vehicle batches and truth of one step from arrays (sim.state_encoding), for a world whose senses are
graph measurements alone: no proximity, target or autopilot stamps (those worlds build each message as a struct)."""

from __future__ import annotations

import numpy as np

from sim.sensing import measured_neighbours
from sim.state_encoding import TruthEncoder, VehicleBatchEncoder
from sim.world_spec import VehicleStates
from transport.messages import SenseMsg, VehicleStateMsg, encode


class BatchPublishing:
    """Payloads of `batch/<first>-<last>/state` for each batch and of `world/truth`, byte for byte the structs'.

    `edges`: the directed graph edges the world measures (None: no senses, as when cameras stand in for them);
    `last_step`: the run's last step, whose layouts are made here (1000 vehicles: ~80 ms for each size of the step's
    int, which a realtime world must not spend at step 128 and 256).
    """

    def __init__(self, batches: tuple[tuple[int, int], ...], count: int, edges: list[tuple[int, int]] | None,
                 last_step: int) -> None:
        neighbours = self.neighbours = None if edges is None else measured_neighbours(edges, count)
        self.batches = [VehicleBatchEncoder(first, last, neighbours) for first, last in batches]
        rows = np.cumsum([0, *(len(n) for n in neighbours)]) if neighbours is not None else None
        # each batch's measurement rows in the world's arrays (observer by observer): [start, end)
        self._rows = [(int(rows[first]), int(rows[last + 1])) if rows is not None else (0, 0) for first, last in batches]
        self._starts = rows  # vehicle i's measurement rows: [rows[i], rows[i + 1])
        self.truth = TruthEncoder(count)
        for encoder in (*self.batches, self.truth):
            encoder.prepare(last_step)

    def batch_payloads(self, step: int, time_s: float, states: VehicleStates, reported: tuple[np.ndarray, ...],
                       holding: np.ndarray, bearings_body: np.ndarray | None,
                       ranges_m: np.ndarray | None) -> list[bytes]:
        """`reported`: (positions, velocities, quaternions) as each vehicle's odometry reports them (its frame)."""
        floats = np.hstack((*reported, states.angular_velocities_body_rps, states.specific_forces_body_mps2))
        bools = np.column_stack((states.armed, states.landed, holding))
        out = []
        for encoder, (start, end) in zip(self.batches, self._rows):
            span = slice(encoder.first, encoder.last + 1)
            senses = () if bearings_body is None else (bearings_body[start:end], ranges_m[start:end])
            out.append(encoder.encode(step, time_s, floats[span], bools[span], *senses))
        return out

    def truth_payload(self, step: int, time_s: float, positions_m: np.ndarray, states: VehicleStates,
                      holding: np.ndarray, closest_pair_m: float = -1.0) -> bytes:
        return self.truth.encode(step, time_s, positions_m, states.velocities_world_mps, states.quaternions_wxyz,
                                 holding, closest_pair_m)

    def single_payloads(self, i: int, step: int, time_s: float, states: VehicleStates,
                        reported: tuple[np.ndarray, ...], holding: np.ndarray,
                        measured: tuple[np.ndarray, np.ndarray] | None) -> tuple[bytes, bytes | None]:
        """`vehicle/<i>/state` and `/sense` (None without senses) of a vehicle outside every batch, as structs."""
        state = encode(VehicleStateMsg(
            agent=i, step=step, time_s=time_s, position_m=reported[0][i].tolist(),
            velocity_world_mps=reported[1][i].tolist(), quaternion_wxyz=reported[2][i].tolist(),
            angular_velocity_body_rps=states.angular_velocities_body_rps[i].tolist(),
            specific_force_body_mps2=states.specific_forces_body_mps2[i].tolist(),
            armed=bool(states.armed[i]), landed=bool(states.landed[i]), holding=bool(holding[i])))
        if measured is None:
            return state, None
        rows = slice(self._starts[i], self._starts[i + 1])
        return state, encode(SenseMsg(agent=i, step=step, time_s=time_s, measurements=list(zip(
            self.neighbours[i], measured[0][rows].tolist(), measured[1][rows].tolist()))))
