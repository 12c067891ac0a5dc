"""The batch form of the built-in bearing law: one call for the agents of a process, beside the per-agent contract."""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import chain

import numpy as np

from agent.algorithm import Observation
from agent.control_stage import Command, ControlStage
from control.bearing_formation_batch import bearing_velocity_batch, saturate_speeds_batch

_NAN3 = (math.nan, math.nan, math.nan)  # a padding row, or a neighbour's bearing to me it did not share


def batch_commands(stages: Sequence[ControlStage], observations: Sequence[Observation]) -> list[Command]:
    """Each stage's command for its observation (which measures a live neighbour): Tron eq. 20 for all of them as
    arrays (control.bearing_formation_batch), then the speed limit, as the per-agent path (ControlStage.command with
    agent.laws.BearingLaw) gives them, bit for bit; an agent whose velocity is not finite takes the per-agent path,
    which says why it holds. Every stage must have a batch law (ControlStage.batch_law)."""
    out: list = [None] * len(stages)
    groups: dict[tuple, list[int]] = {}
    for n, stage in enumerate(stages):
        law = stage.batch_law
        if law is None:
            raise ValueError(f"agent {stage.config.agent_id}'s law {type(stage.law).__name__} has no batch form")
        groups.setdefault((law.gain, law.planar, stage.config.max_speed_mps), []).append(n)
    for (gain, planar, max_speed_mps), members in groups.items():
        velocities = _velocities([stages[n].batch_law for n in members], [observations[n] for n in members],
                                 gain, planar)
        finite = np.all(np.isfinite(velocities), axis=1)
        limited = saturate_speeds_batch(velocities, max_speed_mps)
        for row, n in enumerate(members):
            if finite[row]:
                out[n] = Command(limited[row], False)
            else:  # the per-agent path counts the error and holds with its reason
                out[n] = stages[n].command(observations[n], list(observations[n].shares))
    return out


def _velocities(laws: Sequence, observations: Sequence[Observation], gain: float, planar: bool) -> np.ndarray:
    """Tron eq. 20 for each (law, observation), the rows of all of them padded to the most measured.

    Each neighbour's bearing to me is looked up in an index of its share's rows made once per share for all the
    agents that read it (BearingLaw.mutual_bearings searches the rows per measurement: the same first match)."""
    width = max(len(obs.measurements) for obs in observations)
    measured: list = []
    desired: list = []
    mutual: list = []
    index: dict[int, dict] = {}  # id(a share's rows) -> {neighbour: its first bearing}: the shares outlive the call
    nan3 = _NAN3
    for law, obs in zip(laws, observations):
        rows = obs.measurements
        me, shares, units = law.agent_id, obs.shares, law.desired_units
        for m in rows:
            j = m.neighbour
            measured.append(m.bearing_world)
            desired.append(units[j] or nan3)
            share = shares.get(j)
            if share is None:
                mutual.append(nan3)
                continue
            shared = share.bearings
            found = index.get(id(shared))
            if found is None:
                found = index[id(shared)] = {}
                for row in shared:
                    found.setdefault(row.neighbour, row.bearing_world)
            mutual.append(found.get(me) or nan3)
        pad = [nan3] * (width - len(rows))
        measured += pad
        desired += pad
        mutual += pad
    shape = (len(observations), width, 3)
    return bearing_velocity_batch(_array(measured, shape), _array(desired, shape), _array(mutual, shape), gain, planar)


def _array(rows: list, shape: tuple[int, int, int]) -> np.ndarray:
    """Rows of 3 floats as an array of `shape`, the same floats (flattened first: np.array of 350 tuples took twice
    as long as np.fromiter of their 1,050 floats)."""
    return np.fromiter(chain.from_iterable(rows), float, shape[0] * shape[1] * 3).reshape(shape)
