"""`zenflock bench hosts --quick` (root): round trips within a namespace host and across two hosts' routers, and
the rejoin of a cut host's liveliness token; every namespace it made is gone afterwards."""

import json
import os
import shutil
import subprocess

import pytest

from tests.deploy.conftest import zenflock

pytestmark = [pytest.mark.processes,
              pytest.mark.skipif(os.geteuid() != 0 or shutil.which("ip") is None, reason="needs root and iproute2")]


def test_bench_hosts_quick_prints_both_paths_and_the_rejoin(tmp_path):
    before = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10).stdout
    done = zenflock("bench", "hosts", "--quick", "--json", str(tmp_path / "h.json"), timeout_s=180)
    assert done.returncode == 0, done.stderr[-2000:]
    f = json.loads((tmp_path / "h.json").read_text())
    assert f["within_host_p50_latency_us"] > 0 and f["across_hosts_p50_latency_us"] > 0
    assert f["rejoins_seen"] == f["cuts"] == 1
    assert 0 < f["seen_gone_after_cut_s_median"] < f["cut_s"]  # the lease ran out during the cut
    assert subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10).stdout == before
