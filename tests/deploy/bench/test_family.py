"""`zenflock bench family` (issue 15's quadrotor family): its members, without starting a process.

Every member and its point twin is a valid scenario that plans; the knn graphs are the smallest bearing-rigid ones;
MAVLink members never share a port; --quick is a small subset with one MAVLink member; lockstep leaves MAVLink out;
a row fails for the reason the acceptance names; the CLI prints the member rows as a table.
"""

import json

import pytest

from control.graphs import edges_from_spec
from control.rigidity import bearing_rigidity
from deploy.bench import family
from deploy.bench.family import DURATION_S, Member, desired_formation, family_members, member_row
from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from deploy.user_errors import UsageError
from transport.session import SessionConfig


def _plan(member: Member, vehicle: str, mode: str = "realtime"):
    return make_plan(load_scenario(family.SCENARIO, member.overrides(vehicle=vehicle, mode=mode)), SessionConfig())


def test_every_member_and_its_point_twin_plan_as_the_member_says():
    members = family_members()
    assert len({m.name for m in members}) == len(members) == 40  # 3 x 2 x 2 x 2 x 2, less N=3's knn (= complete)
    assert {(m.count, m.law, m.noise_deg, m.link) for m in members} == {
        (n, law, noise, link) for n in (3, 5, 7) for law in ("bearing", "bearing_distance") for noise in (0.0, 0.5)
        for link in ("zenoh", "mavlink")}
    for m in members:
        quad, point = _plan(m, "quadrotor"), _plan(m, "point")
        for plan, vehicle in ((quad, "quadrotor"), (point, "point")):
            s = plan.scenario
            assert (s.agents.count, s.dimension, s.mode, s.duration_s, s.world.record) == (
                m.count, 3, "realtime", DURATION_S, False), m.name
            assert (s.agents.vehicle, s.control.law, s.sensing.bearing_noise_deg) == (vehicle, m.law, m.noise_deg)
            assert s.control.converge_bearing_deg == max(1.0, 3.0 * m.noise_deg)
            assert plan.range_pairs == (frozenset({(0, 1)}) if m.law == "bearing_distance" else frozenset())
        assert quad.scenario.agents.link == m.link and point.scenario.agents.link == "zenoh"
        assert quad.edges == point.edges and (quad.desired_m == point.desired_m).all()
        assert (quad.initial_m[:, :2] == point.initial_m[:, :2]).all()  # the same start, the quadrotors aloft
        assert bearing_rigidity(quad.desired_m, quad.edges, 3).rigid, m.name


def test_knn_members_fly_the_smallest_bearing_rigid_knn_graph_and_it_is_not_the_complete_one():
    knn = [m for m in family_members() if m.graph.startswith("knn:")]
    assert {m.count for m in knn} == {5, 7}
    for m in knn:
        desired = desired_formation(m.count)
        k = int(m.graph[4:])
        edges = edges_from_spec(m.graph, desired)
        assert bearing_rigidity(desired, edges, 3).rigid
        assert not bearing_rigidity(desired, edges_from_spec(f"knn:{k - 1}", desired), 3).rigid
        assert len(edges) < m.count * (m.count - 1) // 2


def test_mavlink_members_listen_on_ports_no_other_member_uses():
    taken: dict[int, str] = {}
    mavlink = [m for m in family_members() if m.link == "mavlink"]
    assert len(mavlink) == 20
    for m in mavlink:
        plan = _plan(m, "quadrotor")
        ports = [int(a.mavlink_url.rsplit(":", 1)[1]) for a in plan.agents]
        ports += [int(u.rsplit(":", 1)[1]) for u in plan.world.mavlink_endpoints]
        for port in set(ports):
            assert port not in taken, f"{m.name} and {taken.get(port)} share port {port}"
            taken[port] = m.name


def test_quick_is_a_small_realtime_subset_with_both_laws_both_graphs_and_one_mavlink_member():
    full = {m.name: m for m in family_members()}
    quick = family_members(quick=True)
    assert 4 <= len(quick) <= 6 and all(full[m.name] == m for m in quick)  # same names, same ports
    assert sum(m.link == "mavlink" for m in quick) == 1
    assert {m.law for m in quick} == {"bearing", "bearing_distance"}
    assert {m.graph.split(":")[0] for m in quick} == {"complete", "knn"}
    assert {m.noise_deg for m in quick} == {0.0, 0.5} and {m.count for m in quick} == {3, 5, 7}


def test_lockstep_leaves_the_mavlink_members_out_and_a_bad_mode_is_a_usage_error():
    lockstep = family_members(mode="lockstep")
    assert len(lockstep) == 20 and all(m.link == "zenoh" for m in lockstep)
    assert all(_plan(m, "quadrotor", "lockstep").scenario.mode == "lockstep" for m in lockstep[:2])
    with pytest.raises(UsageError, match="--mode must be realtime or lockstep"):
        family_members(mode="sometimes")


def _summary(ttc, final=0.1, status="completed"):
    return {"status": status, "converged": ttc is not None and status == "completed", "time_to_converge_s": ttc,
            "final_bearing_error_deg": {"max": final}, "realtime_factor": 0.99, "loop_deadline_miss_ratio": 0.001}


def test_a_row_passes_only_when_the_quadrotors_converge_and_stay_within_twice_the_point_time():
    m = Member(5, "bearing", "knn:3", 0.5, "zenoh", 24000)
    ok = member_row(m, _summary(6.0), _summary(3.5))
    assert ok["passed"] and ok["ratio"] == 1.71 and ok["threshold_deg"] == 1.5
    assert member_row(m, _summary(8.0), _summary(3.5))["why"] == "ratio > 2"
    assert member_row(m, _summary(None, final=4.0), _summary(3.5))["why"] == "not below 1.5 deg to the end"
    assert member_row(m, _summary(6.0), _summary(None))["why"] == "point run did not converge"
    failed = member_row(m, _summary(None, status="failed"), _summary(3.5))
    assert not failed["passed"] and failed["why"] == "quadrotor run failed"


def test_the_cli_prints_a_bench_s_member_rows_as_a_table_and_writes_them_with_json(tmp_path, monkeypatch):
    from typer.testing import CliRunner

    import deploy.bench
    from deploy.cli import app
    rows = [{"N_col": 3, "law_col": "bearing", "ratio_col": 1.25}, {"N_col": 5, "law_col": "bearing", "ratio_col": None}]
    seen = {}

    def fake_run_bench(name, **options):
        seen.update(options, name=name)
        return {"members_passing": "1 / 2", "members": rows}

    monkeypatch.setattr(deploy.bench, "run_bench", fake_run_bench)
    out = tmp_path / "family.json"
    result = CliRunner().invoke(app, ["bench", "family", "--quick", "--mode", "lockstep", "--json", str(out)],
                                env={"COLUMNS": "200"})
    assert result.exit_code == 0, result.output
    assert (seen["name"], seen["quick"], seen["mode"]) == ("family", True, "lockstep")
    header = next(line for line in result.output.splitlines() if "N_col" in line)
    assert "law_col" in header and "ratio_col" in header and "{" not in header  # columns, not a dict's repr
    assert any("1.25" in line and "bearing" in line for line in result.output.splitlines())
    assert json.loads(out.read_text())["members"] == rows
