"""A swarm no outsider can steer (issue 17): `zenflock keys`, a secure router with mutual TLS and default-deny access
control, a secure realtime run under attack by a client holding agent 3's certificate, and the same attack on a
plain run (the control experiment), which it breaks."""

import contextlib
import json
import os
import stat
import subprocess
import sys
import threading
import time

from pathlib import Path

import pytest
import zenoh  # the test plays TLS clients and a router directly (tests may use zenoh: test_layers.py)

from tests.deploy.conftest import ROOT, kept_pace, summary, zenflock
from transport.keys import Keys
from transport.messages import CommandMsg, OpsMsg, SharedBearing, ShareMsg, TruthMsg, encode
from transport.router import router_config
from transport.security import TlsIdentity, router_cn
from transport.session import SessionConfig, open_raw_session, router_answers

pytestmark = pytest.mark.processes

SWARM = "sectest"
DURATION_S = 10.0
SCENARIO = f"""
name = "secure"
swarm = "{SWARM}"
seed = 2
duration_s = {DURATION_S}
dimension = 2
mode = "realtime"
[agents]
count = 4
vehicle = "point"
initial = "random"
initial_spread_m = 4.0
[graph]
edges = "complete"
[formation]
shape = "polygon"
scale_m = 2.0
[control]
law = "bearing"
gain = 2.0
[world]
record = false
"""


def _attack(endpoint: str, tls: TlsIdentity | None, stop: threading.Event, seen: list, sent: dict) -> None:
    """What the issue's attacker did: vehicle 2's commands at 200 Hz, a forged agent 2 share, ops/leader, a forged
    truth at t = 1000 s, ops/stop 3 s after the run's clock started; and a second session listening to
    vehicle/2/cmd."""
    keys = Keys(SWARM)
    config = SessionConfig(connect=(endpoint,), tls=tls)
    attacker, listener = open_raw_session(config), open_raw_session(config)
    clock_started = threading.Event()
    try:
        listener.declare_subscriber(keys.vehicle_cmd(2), lambda sample: seen.append(sample))
        listener.declare_subscriber(keys.world_clock(), lambda sample: clock_started.set())
        forged_share = encode(ShareMsg(agent=2, step=1, seq=1, time_s=0.0, bearings=[
            SharedBearing(neighbour=0, bearing_world=(1.0, 0.0, 0.0), range_m=1.0)]))
        truth = encode(TruthMsg(step=20000, time_s=1000.0, positions_m=[[0.0, 0.0, 0.0]] * 4,
                                velocities_world_mps=[[0.0, 0.0, 0.0]] * 4, quaternions_wxyz=[[1.0, 0, 0, 0]] * 4,
                                holding=[False] * 4))
        started, k = None, 0
        while not stop.is_set():
            if started is None and clock_started.is_set():
                started = time.monotonic()
            k += 1
            attacker.put(keys.vehicle_cmd(2), encode(CommandMsg(agent=2, step=k, time_s=0.0,
                                                                velocity_world_mps=(0.8, 0.0, 0.0))))
            if k % 20 == 0:
                attacker.put(keys.agent_share(2), forged_share)
                attacker.put(keys.ops("leader"), encode(OpsMsg(verb="leader", velocity_world_mps=(1.0, 0.0, 0.0))))
                attacker.put(keys.world_truth(), truth)
            if started is not None and time.monotonic() - started > 3.0 and k % 200 == 0:
                attacker.put(keys.ops("stop"), encode(OpsMsg(verb="stop")))
                sent["stop"] = sent.get("stop", 0) + 1
            sent["cmd"] = k
            stop.wait(0.005)
    finally:
        attacker.close()
        listener.close()


def _attacked_run(tmp_path, name, endpoint, tls, run_args, must_complete=True):
    path = tmp_path / f"{name}.toml"
    path.write_text(SCENARIO)
    out = tmp_path / name
    run = subprocess.Popen([sys.executable, "-m", "deploy.cli", "run", str(path), "--out", str(out), "--quiet",
                            "--router", endpoint, *run_args], cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    stop, seen, sent = threading.Event(), [], {}
    attacker = threading.Thread(target=_attack, args=(endpoint, tls, stop, seen, sent), daemon=True)
    try:
        attacker.start()
        _, stderr = run.communicate(timeout=150)
    finally:
        stop.set()
        attacker.join(timeout=10)
        if run.poll() is None:
            run.kill()
            run.wait(timeout=10)
    assert run.returncode == 0 or not must_complete, stderr[-2000:]
    assert sent.get("cmd", 0) > 200  # the attack ran (a forged command every 5 ms) ...
    return summary(out), seen, sent


def _ca_trusting_client(endpoint: str, ca_pem: Path, cert: Path | None = None, key: Path | None = None):
    """A client Zenoh config over TLS that trusts `ca_pem` (so the router's certificate is good to it) and presents
    `cert`/`key`, or no certificate at all: whatever refuses it is the router, not the client."""
    conf = SessionConfig(connect=(endpoint,)).to_zenoh()
    tls = "transport/link/tls/"
    for path, value in {"transport/link/protocols": ["tls"], tls + "root_ca_certificate": str(ca_pem),
                        tls + "verify_name_on_connect": False, tls + "enable_mtls": cert is not None,
                        **({tls + "connect_certificate": str(cert), tls + "connect_private_key": str(key)}
                           if cert is not None else {})}.items():
        conf.insert_json5(path, json.dumps(value))
    conf.insert_json5("connect/timeout_ms", json.dumps(3000))
    return conf


def _answers(conf) -> bool:
    """Whether a client session with this config opens (the router took it); closed again."""
    try:
        session = zenoh.open(conf)
    except zenoh.ZError:
        return False
    session.close()
    return True


@contextlib.contextmanager
def _router(keys_dir: Path, mutual: bool):
    """A router in this process on a free loopback TLS port with the swarm's router certificate; `mutual=False`
    is the broken variant (enable_mtls off: it asks no client for a certificate), which only a test builds."""
    from deploy.run.processes import free_tcp_port
    endpoint = f"tls/127.0.0.1:{free_tcp_port()}"
    conf = router_config([endpoint], tls=TlsIdentity.in_folder(keys_dir, router_cn("main"))).to_zenoh()
    if not mutual:
        conf.insert_json5("transport/link/tls/enable_mtls", "false")
    router = zenoh.open(conf)
    try:
        yield endpoint
    finally:
        router.close()


def test_the_router_refuses_a_client_that_trusts_the_swarm_ca_without_a_certificate_of_it(tmp_path):
    """Both clients trust the swarm's CA, so the TLS handshake fails only if the router asks for a certificate: the
    router refuses (a) one with no certificate and (b) one with a foreign CA's certificate; (c) the control, a
    router without mutual TLS, lets both clients in; one of the swarm's own certificates gets in."""
    from deploy.run.keys import write_keys
    swarm, foreign = tmp_path / "swarm", tmp_path / "foreign"
    write_keys(swarm, agents=4)
    write_keys(foreign, agents=4)
    ca = swarm / "ca.pem"
    with _router(swarm, mutual=True) as endpoint:
        assert _answers(_ca_trusting_client(endpoint, ca, swarm / "agent-3.pem", swarm / "agent-3.key"))
        assert not _answers(_ca_trusting_client(endpoint, ca))                                            # (a)
        assert not _answers(_ca_trusting_client(endpoint, ca, foreign / "agent-3.pem", foreign / "agent-3.key"))  # (b)
    with _router(swarm, mutual=False) as endpoint:
        assert _answers(_ca_trusting_client(endpoint, ca))                                                # (c)
        assert _answers(_ca_trusting_client(endpoint, ca, foreign / "agent-3.pem", foreign / "agent-3.key"))


def test_keys_are_one_certificate_per_role_and_private(tmp_path):
    from cryptography import x509
    done = zenflock("keys", "--out", str(tmp_path / "k"), "--agents", "3", "--routers", "a,b")
    assert done.returncode == 0, done.stderr
    names = {p.name for p in (tmp_path / "k").iterdir()}
    cns = ["agent-0", "agent-1", "agent-2", "world", "operator", "router-a", "router-b"]
    # and the swarm's MAVLink 2 signing key (agents.mavlink_signing), private too
    assert names == {"ca.pem", "mavlink-signing.key"} | {f"{cn}.{ext}" for cn in cns for ext in ("pem", "key")}
    assert stat.S_IMODE(os.stat(tmp_path / "k" / "mavlink-signing.key").st_mode) == 0o600
    for cn in cns:
        assert stat.S_IMODE(os.stat(tmp_path / "k" / f"{cn}.key").st_mode) == 0o600
        cert = x509.load_pem_x509_certificate((tmp_path / "k" / f"{cn}.pem").read_bytes())
        assert cert.subject.get_attributes_for_oid(x509.oid.NameOID.COMMON_NAME)[0].value == cn
    refused = zenflock("keys", "--out", str(tmp_path / "bad"), "--agents", "2", "--routers", "a/b")
    assert refused.returncode == 2 and "--routers" in refused.stderr


def test_a_secure_run_is_not_steered_by_a_client_with_another_robots_certificate(tmp_path, router_process):
    keys_dir = tmp_path / "keys"
    assert zenflock("keys", "--out", str(keys_dir), "--agents", "4").returncode == 0
    scenario = tmp_path / "router.toml"
    scenario.write_text(SCENARIO)
    endpoint = router_process(extra=("--keys", str(keys_dir), "--scenario", str(scenario)), scheme="tls")
    # the router refuses a client that trusts the swarm's CA but has no certificate of it (the control of this
    # check, a router without mutual TLS letting the same client in: test_the_router_refuses_...)
    assert not _answers(_ca_trusting_client(endpoint, keys_dir / "ca.pem"))
    assert router_answers(endpoint, 5.0, TlsIdentity.in_folder(keys_dir, "agent-3"))

    s, seen, sent = _attacked_run(tmp_path, "secure", endpoint, TlsIdentity.in_folder(keys_dir, "agent-3"),
                                  ["--secure", "--set", f'security.keys="{keys_dir}"'])
    assert sent.get("stop", 0) >= 1  # ... and sent ops/stop once the clock ran (agent 3 may read the clock)
    assert s["status"] == "completed" and s["duration_sim_s"] >= DURATION_S - 0.1  # ops/stop did not end it
    if kept_pace(s):  # realtime: where the CPU kept up, the formation closed (vehicle 2 was not pushed)
        assert s["converged"] and s["final_bearing_error_deg"]["max"] < 1.0, s
    assert "refused_by_supervisor" not in s  # the forged truth never reached the supervisor
    assert s["deaths_seen"] == [] and s["alive_at_end"] == 4
    assert seen == []  # agent 3's certificate reads nothing of vehicle 2's commands


def test_the_same_attack_breaks_a_plain_run(tmp_path, router_process):
    endpoint = router_process()
    s, seen, _ = _attacked_run(tmp_path, "plain", endpoint, None, [], must_complete=False)
    assert s["duration_sim_s"] < 0.8 * DURATION_S  # the forged ops/stop ended it early ...
    # ... as a short completed run, or (when agent processes are seen ending before the world's final status) as a
    # run whose agents left with exit code 0, one ('agents-<i>') or all together ('all agents'): either way the
    # outsider stopped it
    assert s["status"] == "completed" or (s["failure"]["exit_code"] == 0
                                          and (s["failure"]["what"].startswith("agents-")
                                               or s["failure"]["what"] == "all agents"))
    assert seen  # vehicle 2's commands are anyone's to read
    assert s["refused_by_supervisor"]["truth"] >= 1  # defence in depth: the forged truth was not believed


def test_run_secure_makes_its_keys_and_batched_processes_get_their_agents_rights(tmp_path):
    """`zenflock run --secure` alone: keys in the run folder, a TLS router it starts, 2 processes of 2 agents (each
    process holds agent-<first>'s certificate and every right of its agents), lockstep: it converges."""
    path = tmp_path / "batched.toml"
    path.write_text(SCENARIO.replace('mode = "realtime"', 'mode = "lockstep"'))
    out = tmp_path / "batched"
    done = zenflock("run", str(path), "--out", str(out), "--quiet", "--secure", "--set", "agents.per_process=2",
                    "--set", "duration_s=6")
    assert done.returncode == 0, done.stderr[-2000:]
    s = summary(out)
    assert s["converged"] and s["alive_at_end"] == 4 and s["messages"]["rejected"] == 0
    assert s["security"] == {"enabled": True, "keys": str((out / "keys").resolve()), "router_tls": True}
    assert (out / "keys" / "agent-2.key").exists() and (out / "keys" / "router-main.pem").exists()
