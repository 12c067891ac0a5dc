"""One step of a process's plain bearing-law agents as arrays (agent.array_team): their measurements checked and
rotated, the failsafes, the bearings back from the neighbours' shares, Tron eq. 20 and the speed limit."""

from __future__ import annotations

import math
from itertools import chain

import numpy as np

from agent.algorithm import checked_velocity
from agent.control_stage import _failure
from agent.links.sim import SENSE_BEARING_TOLERANCE, UNIT_SQUARED_NORM_TOLERANCE
from control.bearing_formation_batch import bearing_velocity_batch, saturate_speeds_batch
from transport.messages import MAX_ABS_VALUE

_LOW, _HIGH = (1.0 - SENSE_BEARING_TOLERANCE) ** 2, (1.0 + SENSE_BEARING_TOLERANCE) ** 2
NAN3 = (math.nan, math.nan, math.nan)


def measurements(sense_msgs: list, rotations: list, count: int):
    """Every agent's measurements of the step (SenseMsg.measurements; None: the agent has none), checked as
    agent.links.sim.sense_reading checks them, normalised as it does, and rotated to the world frame (R_wb b, element
    by element as ControlStage.bearings_world computes it): (rows per agent, neighbour ids, ranges, world bearings),
    or None when one is bad (the agent's link counts it)."""
    counts = [len(msg.measurements) if msg is not None else 0 for msg in sense_msgs]
    rows = [m for msg in sense_msgs if msg is not None for m in msg.measurements]
    total = len(rows)
    neighbours = np.fromiter((m.neighbour for m in rows), np.int64, total)
    ranges = np.fromiter((m.range_m for m in rows), float, total)
    body = np.fromiter(chain.from_iterable(m.bearing_body for m in rows), float, 3 * total).reshape(total, 3)
    x, y, z = body[:, 0], body[:, 1], body[:, 2]
    squared = x * x + y * y + z * z
    with np.errstate(invalid="ignore"):
        bad = ((neighbours >= count) | ((ranges == ranges) & ~((ranges >= 0.0) & (ranges <= MAX_ABS_VALUE)))
               | ~((squared >= _LOW) & (squared <= _HIGH)))
    if bad.any():
        return None
    off = ~((squared - 1.0 > -UNIT_SQUARED_NORM_TOLERANCE) & (squared - 1.0 < UNIT_SQUARED_NORM_TOLERANCE))
    if off.any():
        norm = np.sqrt(squared[off])
        x, y, z = x.copy(), y.copy(), z.copy()
        x[off], y[off], z[off] = x[off] / norm, y[off] / norm, z[off] / norm
    r = np.asarray(rotations, dtype=float)[np.repeat(np.arange(len(sense_msgs)), counts)]
    world = np.stack((r[:, 0] * x + r[:, 1] * y + r[:, 2] * z, r[:, 3] * x + r[:, 4] * y + r[:, 5] * z,
                      r[:, 6] * x + r[:, 7] * y + r[:, 8] * z), axis=-1)
    return counts, neighbours, ranges, world


class EdgeTable:
    """The graph edges (i, j) of a process's agents, i one of them: each one's desired unit bearing t*_ij (as eq. 20's
    kernel takes it), and j's bearing to i from j's share, t~_ji."""

    def __init__(self, agents, count: int) -> None:
        keys, units = [], []
        for a in agents:
            desired = a.stage.batch_law.desired_units
            for j in a.table.ids:
                keys.append(a.config.agent_id * (count + 1) + j)
                units.append(desired[j] or NAN3)
        order = np.argsort(keys)
        self.count = count
        self.keys = np.asarray(keys, dtype=np.int64)[order]
        self.desired = np.asarray(units, dtype=float).reshape(-1, 3)[order]
        self.sender = self.keys % (count + 1)  # edge (i, j): j
        self.mutual = np.full((len(keys), 3), math.nan)

    def find(self, keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Each key's edge index (clipped) and whether it is an edge."""
        at = np.minimum(np.searchsorted(self.keys, keys), len(self.keys) - 1)
        return at, self.keys[at] == keys

    def with_shares(self, newest: dict, made: dict[int, tuple]) -> np.ndarray:
        """`mutual` with the senders of `newest` (j -> ShareMsg) taking theirs from their new shares: the first row
        for i of j's share (as BearingLaw.mutual_bearings takes it), NaN where j shared none; `made`: id(share) ->
        (neighbours, world bearings) of the shares made here, read without going through their rows."""
        if not newest:
            return self.mutual
        shares = list(newest.values())
        theirs = [share for share in shares if id(share) not in made]
        ours = [share for share in shares if id(share) in made]
        rows = [b for share in theirs for b in share.bearings]
        n = len(rows)
        measured = [np.fromiter((b.neighbour for b in rows), np.int64, n)]
        bearings = [np.fromiter(chain.from_iterable(b.bearing_world for b in rows), float, 3 * n).reshape(n, 3)]
        sizes = [len(share.bearings) for share in theirs]
        for share in ours:
            neighbours, world = made[id(share)]
            measured.append(neighbours)
            bearings.append(world)
            sizes.append(len(neighbours))
        senders = np.fromiter((share.agent for share in chain(theirs, ours)), np.int64, len(shares))
        keys = np.concatenate(measured) * (self.count + 1) + np.repeat(senders, sizes)
        unique, first = np.unique(keys, return_index=True)  # a share's first row for each neighbour
        at, hit = self.find(unique)
        out = self.mutual.copy()
        out[np.isin(self.sender, senders)] = math.nan
        out[at[hit]] = np.concatenate(bearings)[first[hit]]
        return out


def failsafes(reasons: list[str], nbr: np.ndarray, ids: list[int], age_s: np.ndarray, staleness_s: float,
              measured_rows: np.ndarray) -> None:
    """The holds after the readings' (Agent._control, in its order): `stale neighbours [...]` where a neighbour's
    share is older than staleness_s, then `no live neighbour measured` (ControlStage.command); in place."""
    stale = age_s > staleness_s
    for r in np.flatnonzero(stale.any(axis=1)).tolist():
        if not reasons[r]:
            reasons[r] = f"stale neighbours {nbr[r][stale[r]].tolist()}"
    for r in np.flatnonzero(measured_rows == 0).tolist():
        if not reasons[r]:
            reasons[r] = "no live neighbour measured"


def law_velocities(owners: np.ndarray, n: int, world: np.ndarray, desired: np.ndarray, mutual: np.ndarray,
                   gain: float, planar: bool, max_speed_mps: float, reasons: list[str],
                   law_name: str) -> tuple[np.ndarray, list[int]]:
    """Tron eq. 20 for the n agents on their measured neighbours' rows (`owners`: each row's agent, in order, as
    agent.laws_batch pads them), then the speed limit; an agent whose velocity is not finite holds with the reason
    its own path gives (checked_velocity), `reasons` in place. Returns the velocities and those agents' rows (each a
    plug-in error, as ControlStage counts it)."""
    rows = np.bincount(owners, minlength=n)
    width = max(int(rows.max(initial=0)), 1)
    k = np.arange(len(owners)) - np.concatenate(([0], np.cumsum(rows)[:-1]))[owners]
    padded = np.full((3, n, width, 3), math.nan)
    padded[0, owners, k] = world
    padded[1, owners, k] = desired
    padded[2, owners, k] = mutual
    velocities = bearing_velocity_batch(padded[0], padded[1], padded[2], gain, planar)
    failed = []
    for r in np.flatnonzero(~np.isfinite(velocities).all(axis=1)).tolist():
        if not reasons[r]:
            try:
                checked_velocity(tuple(velocities[r].tolist()), law_name)
            except Exception as exc:  # noqa: BLE001 - the text the agent's own path holds with
                reasons[r] = _failure(law_name, exc)
                failed.append(r)
    return saturate_speeds_batch(velocities, max_speed_mps), failed
