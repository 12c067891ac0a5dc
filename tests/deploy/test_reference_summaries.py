"""Lockstep runs against summaries recorded before the ports-and-plug-ins move: structure changed, behaviour did not.

The references were written by the tree of commit 83e622d (before agent/links/ and the law plug-ins) with the
commands below; on the machine that recorded them the new tree reproduces them bit for bit (==). Floats are
compared to 1e-9 relative here so that a CPU whose BLAS or libm kernels round a last bit differently does not
fail the check; every count, flag, edge and name must match exactly. One key was added to them since:
messages.superseded (vehicle batches an agent process skipped as replaced), 0 in lockstep. Wall-time counters
(late commands, deadline misses, stalls, the realtime factor) are left out of the comparison: the run says instead
whether it was reproducible, and each must be.
"""

import json
import math
from pathlib import Path

import pytest

from tests.deploy.conftest import BEARING7_8S, SCENARIOS, summary, zenflock

pytestmark = pytest.mark.processes

REFERENCE = Path(__file__).parent / "reference"
# wall-time counters: how the machine ran the run, not what the run did (compared apart: the run says whether it was
# reproducible, and a lockstep run on any load must be); the keys of this tree the references predate go too
TIMING_KEYS = {"wall_s", "realtime_factor", "loop_deadline_miss_ratio", "world_stall_s", "world_step_overruns",
               "world_steps_skipped",
               "reproducible", "not_reproducible_because", "kept_pace", "pace_missed_because"}
# superseded: vehicle batches a process behind its clock took several of at once (before the start, a busy machine's
# slow imports; in a step, only with a command missed, which the run's word already reports)
TIMING_MESSAGE_KEYS = {"late_commands", "commands_missed", "superseded"}


def behaviour(s: dict, also_drop: frozenset[str] = frozenset()) -> dict:
    """A summary without its wall-time counters (and `also_drop`'s keys)."""
    out = {k: v for k, v in s.items() if k not in TIMING_KEYS | also_drop}
    out["messages"] = {k: v for k, v in s["messages"].items() if k not in TIMING_MESSAGE_KEYS}
    return out


def reproduction_differences(expected: dict, s: dict, also_drop: frozenset[str] = frozenset()) -> list[str]:
    """Why summary `s` is not a reproduction of `expected`: its own word that it is not reproducible (late or missed
    commands, missed inputs), else every behaviour key that differs."""
    if s["reproducible"] is not True or s["messages"]["late_commands"] or s["messages"]["commands_missed"]:
        return [f"not reproducible: {s['not_reproducible_because']}"]
    return _differences(behaviour(expected, also_drop), behaviour(s, also_drop))

CASES = {
    "bearing7-8s": BEARING7_8S,  # run once a session by the bearing7_8s_run fixture
    # batched traffic (3 agents to a process), bearing+distance law, 30 % share loss
    "loss30-batched-bearing-distance-8s": ("faults/loss30.toml", [
        "--set", "duration_s=8", "--set", "agents.per_process=3", "--set", 'control.law="bearing_distance"',
        "--set", "sensing.range_edges=[[0,1]]"]),
}


def _differences(expected, got, path: str = "") -> list[str]:
    if isinstance(expected, dict) and isinstance(got, dict):
        out = [f"{path}.{k}: missing" for k in expected if k not in got]
        out += [f"{path}.{k}: unexpected" for k in got if k not in expected]
        for k in expected.keys() & got.keys():
            out += _differences(expected[k], got[k], f"{path}.{k}")
        return out
    if isinstance(expected, list) and isinstance(got, list):
        if len(expected) != len(got):
            return [f"{path}: {len(expected)} items expected, got {len(got)}"]
        return [d for i, (a, b) in enumerate(zip(expected, got)) for d in _differences(a, b, f"{path}[{i}]")]
    if isinstance(expected, float) and isinstance(got, float):
        return [] if math.isclose(expected, got, rel_tol=1e-9, abs_tol=1e-12) else [f"{path}: {expected!r} != {got!r}"]
    return [] if expected == got and type(expected) is type(got) else [f"{path}: {expected!r} != {got!r}"]


@pytest.mark.parametrize("name", sorted(CASES))
def test_lockstep_summary_matches_the_reference(tmp_path, request, name):
    if name == "bearing7-8s":  # the session's run of it, which test_multihost.py compares a split run with too
        out = request.getfixturevalue("bearing7_8s_run")
    else:
        scenario, extra = CASES[name]
        out = tmp_path / name
        result = zenflock("run", str(SCENARIOS / scenario), "--out", str(out), "--quiet", *extra)
        assert result.returncode == 0, result.stderr[-2000:]
    s = summary(out)
    # nothing was late (the world had every command in time and every agent its inputs), so the run is the reference
    assert s["not_reproducible_because"] == []
    expected = json.loads((REFERENCE / f"{name}.summary.json").read_text())
    assert reproduction_differences(expected, s) == []


def test_the_comparison_can_fail():
    """Control: a summary one message or one last bit away from the reference is reported."""
    expected = json.loads((REFERENCE / "bearing7-8s.summary.json").read_text())
    changed = json.loads(json.dumps(expected))
    changed["messages"]["received"] += 1
    changed["final_bearing_error_deg"]["max"] *= 1 + 1e-6
    assert len(_differences(expected, changed)) == 2
    assert _differences(expected, expected) == []
    # a wall-time counter is not behaviour: a run with a late command differs from the reference only in them
    late = json.loads(json.dumps(expected))
    late["messages"]["late_commands"], late["loop_deadline_miss_ratio"] = 3, 0.01
    assert _differences(behaviour(expected), behaviour(late)) == [] and len(_differences(expected, late)) == 2
    late.update(reproducible=False, not_reproducible_because=["3 commands came after their step (lost)"])
    assert reproduction_differences(expected, late) == ["not reproducible: ['3 commands came after their step (lost)']"]
