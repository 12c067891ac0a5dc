"""Across hosts for real (issue 18): `zenflock run --hosts HOSTS.toml --netns` lays bearing7 over three network
namespaces (a router each, linked to the world host's; each agent a client of its own host's router) and gives the
single-host summary bit for bit; nothing listens beyond the configured endpoints; every namespace and link goes."""

import json
import os
import re
import shutil
import subprocess
import sys
import time

import pytest

from tests.deploy.conftest import ROOT, SCENARIOS, summary
from tests.deploy.test_reference_summaries import REFERENCE, TIMING_KEYS, _differences

pytestmark = [pytest.mark.processes,
              pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None or shutil.which("ss") is None,
                                 reason="network namespaces need root, iproute2's ip and ss")]

HOSTS = """
[[host]]
name = "a"
world = true
agents = [0, 1, 2]
[[host]]
name = "b"
agents = [3, 4]
[[host]]
name = "c"
agents = [5, 6]
"""
OURS = re.compile(r"^zf[0-9a-f]{6}(a|b|c|br)$")


def _namespaces() -> set[str]:
    listed = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10).stdout
    return {line.split()[0] for line in listed.splitlines() if line.strip()}


def _listening(ns: str) -> set[str]:
    out = subprocess.run(["ip", "netns", "exec", ns, "ss", "-ltnH"], capture_output=True, text=True, timeout=10).stdout
    return {line.split()[3] for line in out.splitlines() if line.strip()}


def test_bearing7_over_three_namespace_hosts_matches_one_host(tmp_path):
    hosts = tmp_path / "hosts.toml"
    hosts.write_text(HOSTS)
    before = _namespaces()
    out = tmp_path / "ns"
    run = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(SCENARIOS / "bearing7.toml"), "--hosts",
                            str(hosts), "--netns", "--set", "duration_s=8", "--out", str(out), "--quiet"],
                           cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    listening: dict[str, set[str]] = {}
    try:
        deadline = time.monotonic() + 150
        while run.poll() is None and time.monotonic() < deadline:
            for ns in _namespaces() - before:
                if OURS.match(ns):
                    listening.setdefault(ns, set()).update(_listening(ns))
            time.sleep(0.2)
        _, stderr = run.communicate(timeout=max(1.0, deadline - time.monotonic()))
    finally:
        if run.poll() is None:
            run.kill()
            run.wait(timeout=10)
    assert run.returncode == 0, stderr[-2000:]
    got = {k: v for k, v in summary(out).items() if k not in TIMING_KEYS}
    assert _differences(json.loads((REFERENCE / "bearing7-8s.summary.json").read_text()), got) == []
    assert {p.name for p in (out / "logs").iterdir()} >= {"router.log", "router-b.log", "router-c.log"}
    # each host's router listens on its own address and its own loopback, one port; nothing on 0.0.0.0
    hosts_seen = {ns[-1]: found for ns, found in listening.items() if not ns.endswith("br")}
    assert set(hosts_seen) == {"a", "b", "c"}
    for host, found in hosts_seen.items():
        assert found, f"host {host}: nothing listened"
        addresses = {a.rsplit(":", 1)[0] for a in found}
        assert addresses <= {"127.0.0.1", f"10.231.0.{'abc'.index(host) + 2}"}, (host, found)
        assert len({a.rsplit(":", 1)[1] for a in found}) == 1
    assert _namespaces() == before  # every namespace made is gone
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True, timeout=10).stdout
    assert not re.search(r"\bzf[0-9a-f]{6}op", links)
