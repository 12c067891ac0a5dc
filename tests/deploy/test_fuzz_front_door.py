"""Fuzzing the front door (hypothesis): whatever a scenario file or a command line holds, the answer is a plan or
one line naming the problem (ScenarioError / UsageError; exit 2 from the CLI), never another exception or a hang."""

import json
import math
import subprocess
import sys
import re
import tomllib

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from deploy.check import check_scenario
from deploy.run.plan import make_plan
from deploy.scenario import ScenarioError, load_scenario
from deploy.user_errors import UsageError
from tests.deploy.conftest import ROOT, SCENARIOS
from transport.session import SessionConfig

BEARING7 = (SCENARIOS / "bearing7.toml").read_text()

SECTIONS = {
    "": ["name", "seed", "duration_s", "dimension", "mode", "swarm", "nosuch"],
    "agents": ["count", "vehicle", "initial", "initial_spread_m", "initial_yaw", "static", "altitude_m",
               "per_process", "link", "mavproxy"],
    "graph": ["edges"],
    "formation": ["shape", "scale_m", "points"],
    "sensing": ["mode", "bearing_noise_deg", "range_noise_rel", "range_edges", "camera_hz", "fov_deg", "width",
                "height", "cameras", "marker_radius_m"],
    "control": ["law", "params", "gain", "distance_gain", "rate_hz", "max_speed_mps", "converge_bearing_deg",
                "staleness_s"],
    "network": ["loss", "burst_loss", "burst_length", "latency_ms", "jitter_ms", "duplicate"],
    "leader": ["agent", "velocity_mps"],
    "world": ["physics_hz", "lockstep_deadline_s", "record"],
    "estimation": ["plugins", "params"],
    "[faults]": ["at_s", "kind", "agent", "for_s", "groups"],
}
WORDS = ["random", "perturbed", "knn:3", "knn:0", "knn:99", "complete", "ring", "points", "polygon", "line",
         "vision", "geometric", "lockstep", "realtime", "quadrotor", "point", "bearing", "bearing_distance", "ibvr",
         "all", "mavlink", "kill", "freeze", "partition", "hide", "..", "/tmp/x", "../../x", "s\u00e9", ""]


def toml_float(x: float) -> str:
    return "nan" if math.isnan(x) else ("inf" if x > 0 else "-inf") if math.isinf(x) else repr(x)


SCALARS = st.one_of(
    st.floats().map(toml_float),
    st.integers(-3, 12).map(str),
    st.integers(-2**80, 2**80).map(str),
    st.booleans().map(lambda b: "true" if b else "false"),
    st.sampled_from(WORDS).map(json.dumps),
    st.text(max_size=12).map(lambda s: json.dumps(s, ensure_ascii=False)),
)
VALUES = st.recursive(SCALARS, lambda inner: st.one_of(
    st.lists(inner, max_size=8).map(lambda xs: "[" + ", ".join(xs) + "]"),
    st.dictionaries(st.sampled_from(["k", "gain", "x"]), inner, max_size=3).map(
        lambda d: "{" + ", ".join(f"{k} = {v}" for k, v in d.items()) + "}")), max_leaves=6)
# values a key may well take, so that examples get past the first key into planning and the rigidity test
PLAUSIBLE = st.one_of(st.floats(0.05, 20.0).map(repr), st.integers(0, 6).map(str),
                      st.sampled_from(WORDS[:-4]).map(json.dumps),
                      st.sampled_from(["[[0, 1], [1, 2]]", "[[0, 1, 2]]", "[1.0, 0.5]", "[0, 1]", "[]"]))
VALUES = st.one_of(PLAUSIBLE, PLAUSIBLE, VALUES)
# a swarm this machine can plan in a blink, or one the memory estimate refuses: never a slow middle
COUNTS = st.one_of(st.integers(-2, 12), st.sampled_from([10_000, 10**30])).map(str)


def toml_value(value) -> str:
    """A Python value of a parsed scenario as TOML text (strings, numbers, booleans, arrays)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return toml_float(value)
    if isinstance(value, list):
        return "[" + ", ".join(map(toml_value, value)) + "]"
    return json.dumps(value) if isinstance(value, str) else str(value)


BASE = {section: {k: toml_value(v) for k, v in table.items()} for section, table in
        [("", {k: v for k, v in tomllib.loads(BEARING7).items() if not isinstance(v, dict)}),
         *((k, v) for k, v in tomllib.loads(BEARING7).items() if isinstance(v, dict))]}


@st.composite
def scenario_texts(draw) -> bytes:
    """bearing7 (or nothing) with random keys of known sections (some unknown) set to random TOML values, or
    random bytes."""
    if draw(st.integers(0, 9)) == 0:  # bytes, or text in an encoding that is not UTF-8
        return draw(st.binary(max_size=200) | st.text(min_size=1, max_size=20).map(lambda t: t.encode("utf-16")))
    tables = {k: dict(v) for k, v in BASE.items()} if draw(st.booleans()) else {}
    for section in draw(st.lists(st.sampled_from(sorted(SECTIONS)), max_size=3, unique=True)):
        keys = draw(st.lists(st.sampled_from(SECTIONS[section] + ["nosuch"]), min_size=1, max_size=3, unique=True))
        tables.setdefault(section, {}).update({k: draw(COUNTS if k == "count" else VALUES) for k in keys})
    lines = [f"{k} = {v}" for k, v in tables.pop("", {}).items()]  # top-level keys before any table
    for section, table in tables.items():
        lines += [f"[{section}]", *(f"{k} = {v}" for k, v in table.items())]
    return "\n".join(lines).encode()


SAFE_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]{0,63}")


def finite_numbers(value) -> bool:
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, dict):
        return all(finite_numbers(v) for v in value.values())
    if isinstance(value, (list, tuple)):
        return all(finite_numbers(v) for v in value)
    return True


def plan_or_one_line(load) -> None:
    """A valid plan (a safe name, every number finite, a finite start), or a one-line ScenarioError/UsageError."""
    try:
        scenario = load()
        check_scenario(scenario, echo=lambda *_: None)
        plan = make_plan(scenario, SessionConfig())
    except (ScenarioError, UsageError) as exc:
        assert "\n" not in str(exc) and str(exc)
        return
    assert SAFE_NAME.fullmatch(scenario.name), scenario.name
    assert finite_numbers(scenario.model_dump()), scenario
    assert np.isfinite(plan.initial_m).all() and np.isfinite(plan.desired_m).all()
    assert all(c.leader_velocity_mps is None or np.isfinite(c.leader_velocity_mps).all() for c in plan.agents)


@pytest.mark.slow
@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=scenario_texts())
def test_any_scenario_file_gives_a_plan_or_one_line(tmp_path, text):
    path = tmp_path / "fuzzed.toml"
    path.write_bytes(text)
    plan_or_one_line(lambda: load_scenario(path))


OVERRIDE_KEYS = st.one_of(
    st.sampled_from([f"{s}.{k}" if s and not s.startswith("[") else k for s, ks in SECTIONS.items() for k in ks]),
    st.sampled_from(["name.x", "agents.count.x", "nosuch.x", ".", "agents.", "faults.0.at_s", "control.params.k"]),
    st.text(max_size=10))
JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.floats() | st.integers(-2**70, 2**70) | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=4), inner, max_size=3), max_leaves=8)


@pytest.mark.slow
@settings(max_examples=50, deadline=None)
@given(overrides=st.dictionaries(OVERRIDE_KEYS, JSON_VALUES, max_size=3))
def test_any_set_overrides_give_a_plan_or_one_line(overrides):
    """`--set KEY=JSON` values (NaN and Infinity parse as JSON floats) on a good scenario."""
    if "agents.count" in overrides and not (isinstance(overrides["agents.count"], int) and
                                            overrides["agents.count"] < 13):
        overrides["agents.count"] = 10**6  # planned in a blink or refused by the memory estimate
    plan_or_one_line(lambda: load_scenario(SCENARIOS / "bearing7.toml", overrides))


def _with_top_level(line: str) -> str:
    return line + "\n" + BEARING7.replace('name = "bearing7"\n', "" if line.startswith("name") else 'name = "bearing7"\n')


BAD_FILES = st.one_of(
    st.binary(min_size=1, max_size=64).filter(lambda b: b"\x00" in b or b"\xff" in b),
    st.sampled_from(["duration_s", "seed"]).flatmap(lambda k: st.sampled_from(
        ["nan", "inf", "-inf", "-1", "1e300", str(2**64)]).map(lambda v: f"{k} = {v}")).map(_with_top_level).map(str.encode),
    st.text(min_size=1, max_size=12).filter(lambda s: not s[:1].isalnum() or not s.isascii()).map(
        lambda s: _with_top_level(f"name = {json.dumps(s, ensure_ascii=False)}").encode()),
)
BAD_RUN_ARGS = st.one_of(
    st.integers(max_value=-1).map(lambda s: ["--seed", str(s)]),
    st.integers(min_value=2**32).map(lambda s: ["--seed", str(s)]),
    st.integers(max_value=0).map(lambda n: ["--agents", str(n)]),
    st.sampled_from(["name", "seed", "mode"]).flatmap(lambda k: st.text(
        alphabet="abcxyz_", min_size=1, max_size=6).map(lambda sub: ["--set", f"{k}.{sub}=1"])),
    st.sampled_from(["NaN", "Infinity", "-Infinity", "1e999"]).map(lambda v: ["--set", f"control.gain={v}"]),
)


@pytest.mark.processes
@settings(max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(case=st.one_of(BAD_FILES.map(lambda b: ("check", b)), BAD_RUN_ARGS.map(lambda a: ("run", a))))
def test_the_real_cli_answers_bad_input_with_one_line_and_exit_2(tmp_path, case):
    verb, what = case
    if verb == "check":
        path = tmp_path / "bad.toml"
        path.write_bytes(what)
        args = ["check", str(path)]
    else:
        args = ["run", str(SCENARIOS / "bearing7.toml"), "--quiet", "--out", str(tmp_path / "never"), *what]
    result = subprocess.run([sys.executable, "-m", "deploy.cli", *args], capture_output=True, text=True,
                            timeout=60, cwd=ROOT)
    lines = result.stderr.strip().splitlines()
    assert result.returncode == 2, (args, result.stderr[-2000:])
    assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.stderr[-2000:])
    assert not (tmp_path / "never").exists()  # refused before anything was written or started
