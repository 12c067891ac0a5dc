"""Two "hosts" on loopback: two routers linked to each other, world and 4 agents on one, 3 agents on the other."""

import asyncio
import json
from pathlib import Path

import pytest

from deploy.run.plan import make_plan
from deploy.scenario import load_scenario
from deploy.run.supervisor import RunOptions, Supervisor
from tests.deploy.conftest import SCENARIOS, summary
from tests.deploy.test_reference_summaries import reproduction_differences
from transport.session import SessionConfig

pytestmark = pytest.mark.processes


def test_two_linked_routers_converge_like_one(tmp_path, router_process, bearing7_8s_run):
    host_a = router_process()
    host_b = router_process(connect=host_a)
    path = SCENARIOS / "bearing7.toml"
    overrides = {"agents.per_process": 1, "duration_s": 8.0}  # the bearing7_8s_run fixture's run (converged at 5.7 s)
    plan = make_plan(load_scenario(path, overrides), SessionConfig(connect=(host_a,)))
    opts = RunOptions(scenario_path=path, out_dir=Path(tmp_path) / "two-hosts", router=host_a, overrides=overrides,
                      progress=False, extra_agent_routers={i: host_b for i in (4, 5, 6)})
    two_hosts = asyncio.run(asyncio.wait_for(Supervisor(plan, opts).run(), 180))
    assert two_hosts["converged"] is True and two_hosts["alive_at_end"] == 7
    # lockstep is reproducible, so the split run must match a single-router run to the last digit (README):
    # the whole summary, every float with ==, apart from the wall-clock figures. The single-router run is the
    # session's `zenflock run bearing7.toml --set duration_s=8` (its own router; the reference summary's run too)
    single = summary(bearing7_8s_run)
    assert single["reproducible"] is True  # (its wall-time counters apart, as are RSS and CPU: `resources`)
    assert reproduction_differences(single, two_hosts, frozenset({"resources"})) == []
    log_b = (Path(tmp_path) / "two-hosts" / "logs" / "agents-5.log").read_text()
    assert "error" not in log_b.lower()


def test_a_secure_swarm_over_two_linked_routers_converges_like_one(tmp_path, router_process):
    """Mutual TLS router to router (router-a, router-b certificates) and each router's access control: the split
    secure run gives the summary of the plain single-router run (the reference bearing7-8s, the same scenario):
    security changes who may speak, not a single number."""
    from tests.deploy.conftest import zenflock
    from tests.deploy.test_reference_summaries import REFERENCE
    from transport.security import OPERATOR_CN, TlsIdentity
    keys = Path(tmp_path) / "keys"
    assert zenflock("keys", "--out", str(keys), "--agents", "7", "--routers", "a,b").returncode == 0
    path = SCENARIOS / "bearing7.toml"
    overrides = {"agents.per_process": 1, "duration_s": 8.0, "security.enabled": True, "security.keys": str(keys)}
    sets = [arg for k, v in overrides.items() for arg in ("--set", f"{k}={json.dumps(v)}")]
    secure = ("--keys", str(keys), "--scenario", str(path), *sets)
    host_a = router_process(extra=(*secure, "--name", "a"), scheme="tls")
    host_b = router_process(connect=host_a, extra=(*secure, "--name", "b"), scheme="tls")
    tls = TlsIdentity.in_folder(keys, OPERATOR_CN)
    plan = make_plan(load_scenario(path, overrides), SessionConfig(connect=(host_a,), tls=tls))
    opts = RunOptions(scenario_path=path, out_dir=Path(tmp_path) / "two-hosts", router=host_a, overrides=overrides,
                      progress=False, extra_agent_routers={i: host_b for i in (4, 5, 6)}, tls=tls)
    split = asyncio.run(asyncio.wait_for(Supervisor(plan, opts).run(), 180))
    assert split["converged"] is True and split["alive_at_end"] == 7
    expected = json.loads((REFERENCE / "bearing7-8s.summary.json").read_text())
    assert split["security"]["enabled"] is True and split["security"]["router_tls"] is True
    assert reproduction_differences(expected, split, frozenset({"resources", "security"})) == []
