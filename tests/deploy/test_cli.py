"""The CLI for people: bad input is one line on stderr and exit code 2; check reports rigidity."""

import pytest

from tests.deploy.conftest import SCENARIOS, zenflock

pytestmark = pytest.mark.processes


def write(tmp_path, text):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


def test_unknown_scenario_key_exits_2_with_one_line_naming_it(tmp_path):
    path = write(tmp_path, "name = 'x'\n[agents]\ncuont = 3\n")
    result = zenflock("run", str(path), "--quiet", timeout_s=60)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "agents.cuont" in lines[0] and "unknown key" in lines[0]


def test_bad_value_names_the_key_path(tmp_path):
    path = write(tmp_path, "[control]\ngain = -1.0\n")
    result = zenflock("check", str(path), timeout_s=60)
    assert result.returncode == 2
    assert "control.gain" in result.stderr and result.stderr.count("\n") == 1


def test_missing_file_and_bad_toml_are_one_line_errors(tmp_path):
    assert zenflock("check", str(tmp_path / "nope.toml"), timeout_s=60).returncode == 2
    result = zenflock("check", str(write(tmp_path, "name = [")), timeout_s=60)
    assert result.returncode == 2 and "not valid TOML" in result.stderr


def test_range_edge_not_in_graph_is_named(tmp_path):
    path = write(tmp_path, "[graph]\nedges = 'ring'\n[sensing]\nrange_edges = [[0, 3]]\n")
    result = zenflock("check", str(path), timeout_s=60)
    assert result.returncode == 2 and "sensing.range_edges" in result.stderr


def test_check_reports_rigidity_and_warns_with_a_reason(tmp_path):
    ok = zenflock("check", str(SCENARIOS / "bearing7.toml"), timeout_s=60)
    assert ok.returncode == 0 and "infinitesimally bearing-rigid" in ok.stdout
    square = write(tmp_path, "[agents]\ncount = 4\n[graph]\nedges = 'ring'\n[formation]\nshape = 'polygon'\n")
    flexible = zenflock("check", str(square), timeout_s=60)
    assert flexible.returncode == 1
    assert "NOT bearing-rigid" in flexible.stdout and "warning:" in flexible.stdout


def test_usage_errors_exit_2():
    assert zenflock("agent", "--scenario", str(SCENARIOS / "bearing7.toml"), timeout_s=60).returncode == 2
    assert zenflock("run", timeout_s=60).returncode == 2
    assert zenflock("agent", "--scenario", str(SCENARIOS / "bearing7.toml"), "--id", "99", timeout_s=60).returncode == 2
