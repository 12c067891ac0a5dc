"""Random bytes on every key a live agent subscribes to: counted in decode_errors, the run carries on and converges."""

import subprocess
import sys
import time

import numpy as np
import pytest
import zenoh  # noqa: F401  (tests may use zenoh directly to play a hostile peer)

from tests.deploy.conftest import ROOT, SCENARIOS, summary
from transport.session import SessionConfig, open_raw_session

pytestmark = pytest.mark.processes


@pytest.mark.parametrize("per_process", [1, 4])
def test_random_bytes_on_every_subscribed_key_are_counted_and_harmless(tmp_path, router_process, per_process):
    """One agent per process (per-agent keys), and four (the batch keys a process of several agents shares)."""
    endpoint = router_process()
    out = tmp_path / "fuzzed"
    run = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(SCENARIOS / "bearing7.toml"), "--out",
                            str(out), "--quiet", "--router", endpoint, "--set", "duration_s=12",
                            "--set", f"agents.per_process={per_process}",
                            "--set", 'swarm="bearing7"'],  # pinned: the hostile peer writes under zf/bearing7/
                           cwd=ROOT,
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    session = open_raw_session(SessionConfig(connect=(endpoint,)))
    rng = np.random.default_rng(0)
    keys = ["world/clock", "ops/leader", "ops/start"]
    for i in range(7):
        keys += [f"vehicle/{i}/state", f"vehicle/{i}/sense", f"agent/{i}/share"]
    if per_process > 1:  # what the agents and the world then subscribe to instead
        keys += [f"batch/{span}/{kind}" for span in ("0-3", "4-6") for kind in ("state", "share", "cmd")]
    sent = 0
    try:
        deadline = time.monotonic() + 120
        while run.poll() is None and time.monotonic() < deadline:
            for key in keys:
                session.put(f"zf/bearing7/{key}", rng.bytes(int(rng.integers(0, 200))))
                sent += 1
            time.sleep(0.02)
        stdout, stderr = run.communicate(timeout=60)
    finally:
        session.close()
        if run.poll() is None:
            run.kill()
            run.wait(timeout=10)
    assert run.returncode == 0, stderr[-2000:]
    s = summary(out)
    assert sent > 1000
    assert s["messages"]["decode_errors"] > 500
    assert s["alive_at_end"] == 7
    assert s["converged"] is True
