"""Careless input never surprises: each case of issue 20's list is one `error:` line on stderr and exit code 2.

Most cases run the real entry point (`deploy.cli.main`) in this process: none may start a process (the autouse
guard of tests/conftest.py fails a test that tries), so each must be refused before anything is spawned.
"""

import json
import os
import socket
import sys

import pytest

from deploy.cli import main
from tests.deploy.conftest import SCENARIOS, summary, zenflock

BEARING7 = (SCENARIOS / "bearing7.toml").read_text()
SEVEN_POINTS = "[[0, 0], [1, 0], [2, 0], [3, 0], [4, 0], [5, 0], [6, 0]]"


def cli(monkeypatch, capsys, *args: str) -> tuple[int, str]:
    """`zenflock ARGS` in this process: its exit code and stderr."""
    monkeypatch.setattr(sys, "argv", ["zenflock", *args])
    with pytest.raises(SystemExit) as exit_:
        main()
    return exit_.value.code, capsys.readouterr().err


def assert_one_error_line(code: int, stderr: str, *words: str) -> None:
    lines = stderr.strip().splitlines()
    assert code == 2, stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith("error: "), stderr[-2000:]
    for word in words:
        assert word in lines[0], (word, lines[0])


def scenario(tmp_path, text: str | bytes, name: str = "s.toml"):
    path = tmp_path / name
    path.write_bytes(text if isinstance(text, bytes) else text.encode())
    return path


# a scenario file's content -> words the one line must hold
FILE_CASES = {
    "binary": (b"\x00\x01\xff\xfe\x89PNG\r\n\x1a\n", "UTF-8"),
    "latin-1": ("name = 'caf\xe9'\n".encode("latin-1"), "UTF-8"),
    "empty": ("", "empty scenario"),
    "only comments": ("# a scenario\n\n   \n", "empty scenario"),
    "name ..": ('name = ".."\n', "name"),
    "absolute name": ('name = "/tmp/x"\n', "name"),
    "name climbing out": ('name = "../../x"\n', "name"),
    "unicode name": ('name = "b\u00e9aring\u2603"\n', "name"),
    "empty name": ('name = ""\n', "name"),
    "name with a newline": ('name = "a\\nb"\n', "name"),
    "inf gain": ("[control]\ngain = inf\n", "control.gain", "finite"),
    "inf max speed": ("[control]\nmax_speed_mps = inf\n", "control.max_speed_mps", "finite"),
    "huge max speed": ("[control]\nmax_speed_mps = 1e6\n", "control.max_speed_mps", "100"),
    "nan gain": ("[control]\ngain = nan\n", "control.gain", "finite"),
    "a boolean gain": ("[control]\ngain = true\n", "control.gain", "number"),
    "a count of 7.0": ("[agents]\ncount = 7.0\n", "agents.count", "integer"),
    "inf duration": ("duration_s = inf\n", "duration_s", "finite"),
    "a year's duration": ("duration_s = 3.2e7\n", "duration_s", "86400"),
    "inf spread": ("[agents]\ninitial_spread_m = inf\n", "agents.initial_spread_m", "finite"),
    "inf initial coordinate": (f"[agents]\ninitial = {SEVEN_POINTS.replace('[6, 0]', '[6, inf]')}\n",
                               "agents.initial.6.1", "finite"),
    "nan leader velocity": ("[leader]\nvelocity_mps = [nan, 0.0]\n", "leader.velocity_mps.0", "finite"),
    "inf leader velocity": ("[leader]\nvelocity_mps = [0.0, -inf, 0.0]\n", "leader.velocity_mps.1", "finite"),
    "inf formation point": (f"[formation]\nshape = 'points'\npoints = {SEVEN_POINTS.replace('[1, 0]', '[inf, 0]')}\n",
                            "formation.points.1.0", "finite"),
    "triple range edge": ("[sensing]\nrange_edges = [[0, 1, 2]]\n", "sensing.range_edges", "pair"),
    "negative proximity radius": ("[sensing]\nproximity_radius_m = -1\n", "sensing.proximity_radius_m"),
    "cbf without proximity": ("[sensing]\nproximity_radius_m = 0\n[control]\nsafety = 'cbf'\n",
                              "control.safety = cbf", "sensing.proximity_radius_m >= 1.21 m", "got 0"),
    "cbf proximity short of its reach": ("[sensing]\nproximity_radius_m = 3\n[control]\nsafety = 'cbf'\n"
                                         "max_speed_mps = 5\n", "sensing.proximity_radius_m >= 5.05 m"),
    "flocking without ranges": ("[control]\nlaw = 'flocking'\n", "control.law = flocking", "sensing.range_edges"),
    "cbf by camera on a ring": ("[graph]\nedges = 'ring'\n[sensing]\nmode = 'vision'\nrange_edges = 'all'\n"
                                "[control]\nsafety = 'cbf'\n", "sensing.mode = vision", "graph.edges"),
    "inf fault time": ("[[faults]]\nat_s = inf\nkind = 'kill'\n", "faults.0.at_s", "finite"),
    "inf latency": ("[network]\nlatency_ms = inf\n", "network.latency_ms", "finite"),
    "nan plug-in param": ("[control]\nparams = {k = nan}\n", "control.params", "finite"),
    "negative seed": ("seed = -5\n", "seed"),
    "seed over 2**32-1": ("seed = 4294967296\n", "seed"),
}


@pytest.mark.parametrize("case", sorted(FILE_CASES))
def test_a_bad_scenario_file_is_one_line(tmp_path, monkeypatch, capsys, case):
    text, *words = FILE_CASES[case]
    assert_one_error_line(*cli(monkeypatch, capsys, "check", str(scenario(tmp_path, text))), *words)


def test_ten_thousand_agents_are_refused_naming_the_memory_estimate(tmp_path, monkeypatch, capsys):
    """Refused before planning (which took 28 s) and before check's rigidity SVD (11.9 GiB)."""
    path = scenario(tmp_path, BEARING7.replace("count = 7", "count = 10000"))
    for verb in ("check", "run"):
        code, err = cli(monkeypatch, capsys, verb, str(path), *(["--quiet"] if verb == "run" else []))
        assert_one_error_line(code, err, "agents.count = 10000", "GiB", "estimate", "available")


def test_a_directory_and_an_unreadable_path_are_one_line(tmp_path, monkeypatch, capsys):
    assert_one_error_line(*cli(monkeypatch, capsys, "check", str(tmp_path)), "directory")
    inside_a_file = scenario(tmp_path, BEARING7) / "inner.toml"
    assert_one_error_line(*cli(monkeypatch, capsys, "check", str(inside_a_file)), "cannot read")
    # a path nobody can read, root included (root reads a file whatever its mode): a Unix socket (open: ENXIO)
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(tmp_path / "socket.toml"))
        assert_one_error_line(*cli(monkeypatch, capsys, "check", str(tmp_path / "socket.toml")), "cannot read")
    if os.geteuid() != 0:  # and a mode-0 file, for whoever is not root
        locked = scenario(tmp_path, BEARING7, "locked.toml")
        locked.chmod(0)
        assert_one_error_line(*cli(monkeypatch, capsys, "check", str(locked)), "cannot read")


# command-line arguments of `zenflock run bearing7.toml --quiet ...` -> words the one line must hold
RUN_CASES = {
    "--set through a string": (["--set", "name.x=1"], "name.x", "not a table"),
    "--set of an unknown table": (["--set", "nosuch.x=1"], "nosuch", "unknown key"),  # one line on main already
    "--set with an empty key part": (["--set", "agents..count=3"], "empty key part"),
    "--set of infinity": (["--set", "control.max_speed_mps=Infinity"], "control.max_speed_mps", "finite"),
    "--set of NaN": (["--set", "control.gain=NaN"], "control.gain", "finite"),
    "--set of a bad name": (["--set", 'name=".."'], "name"),
    "negative --seed": (["--seed", "-5"], "seed"),
    "--seed over 2**32-1": (["--seed", "4294967296"], "seed"),
    "--seed not a number": (["--seed", "abc"], "--seed"),
    "--out at a file": (["--out", str(SCENARIOS / "bearing7.toml")], "--out", "not a folder"),
    "--out where nothing can be written": (["--out", "/sys/zenflock-run"], "--out", "cannot write"),
    "an unknown option": (["--nosuch"], "--nosuch"),
}


@pytest.mark.parametrize("case", sorted(RUN_CASES))
def test_a_bad_run_argument_is_one_line(monkeypatch, capsys, case):
    args, *words = RUN_CASES[case]
    code, err = cli(monkeypatch, capsys, "run", str(SCENARIOS / "bearing7.toml"), "--quiet", *args)
    assert_one_error_line(code, err, *words)


def test_an_out_folder_holding_a_run_is_refused_without_force(tmp_path, monkeypatch, capsys):
    for previous in ("summary.json", "logs"):
        out = tmp_path / previous
        out.mkdir()
        (out / previous).mkdir() if previous == "logs" else (out / previous).write_text("{}")
        code, err = cli(monkeypatch, capsys, "run", str(SCENARIOS / "bearing7.toml"), "--quiet", "--out", str(out))
        assert_one_error_line(code, err, "previous run", previous, "--force")
        assert (out / previous).exists()  # nothing of the previous run was touched


@pytest.mark.slow
def test_an_unreachable_router_is_one_line_before_anything_starts(tmp_path, monkeypatch, capsys):
    """A dead port: refused after at most ROUTER_CONNECT_S of trying (it was a traceback after 10 s, with the world
    and agents already spawned; here the guard would fail the test if anything were spawned)."""
    from deploy.run.processes import free_tcp_port
    dead = f"tcp/127.0.0.1:{free_tcp_port()}"
    code, err = cli(monkeypatch, capsys, "run", str(SCENARIOS / "bearing7.toml"), "--quiet", "--router", dead,
                    "--out", str(tmp_path / "never"))
    assert_one_error_line(code, err, "--router", dead, "no Zenoh router")
    assert not (tmp_path / "never").exists()


@pytest.mark.processes
def test_force_replaces_a_previous_run_and_leaves_none_of_its_files(tmp_path):
    out = tmp_path / "run"
    (out / "logs").mkdir(parents=True)
    (out / "logs" / "agents-12.log").write_text("an agent of an earlier, larger run\n")
    (out / "summary.json").write_text(json.dumps({"scenario": "earlier"}))
    (out / "notes.txt").write_text("not a run's file: kept\n")
    result = zenflock("run", str(SCENARIOS / "bearing7.toml"), "--out", str(out), "--quiet", "--force",
                      "--agents", "3", "--set", 'graph.edges="knn:2"', "--set", "duration_s=2", timeout_s=120)
    assert result.returncode == 0, result.stderr[-2000:]
    assert not (out / "logs" / "agents-12.log").exists()
    assert sorted(p.name for p in (out / "logs").glob("agents-*.log")) == [f"agents-{i}.log" for i in range(3)]
    assert summary(out)["scenario"] == "bearing7"
    assert (out / "notes.txt").exists()


@pytest.mark.processes
def test_two_runs_on_one_router_at_once_converge_as_when_alone(tmp_path, router_process):
    """Each run has its own swarm id (name + random suffix), so the two never mix: both end exactly where a run
    alone ends (the lockstep reference summary of bearing7, 8 s)."""
    import subprocess
    from tests.deploy.conftest import ROOT
    from tests.deploy.test_reference_summaries import REFERENCE, reproduction_differences
    endpoint = router_process()
    runs = [subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(SCENARIOS / "bearing7.toml"),
                              "--out", str(tmp_path / f"run{k}"), "--quiet", "--router", endpoint,
                              "--set", "duration_s=8"], cwd=ROOT, stdout=subprocess.DEVNULL,
                             stderr=subprocess.PIPE, text=True) for k in range(2)]
    try:
        errors = [run.communicate(timeout=240)[1] for run in runs]
    finally:
        for run in runs:
            if run.poll() is None:
                run.kill()
                run.wait(timeout=10)
    expected = json.loads((REFERENCE / "bearing7-8s.summary.json").read_text())
    for k, run in enumerate(runs):
        assert run.returncode == 0, errors[k][-2000:]
        # final errors, message counts, to the last bit (and nothing late: reproducible)
        assert (diffs := reproduction_differences(expected, summary(tmp_path / f"run{k}"))) == [], diffs
