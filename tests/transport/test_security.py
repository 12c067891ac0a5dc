"""transport.security: the access control of a secure swarm, default deny, role by role (the routers enforce it:
tests/deploy/run/test_secure_run.py puts an attacker in front of one)."""

import pytest

from transport.keys import Keys
from transport.security import TlsIdentity, access_control


def _rights(acl: dict, subject: str) -> dict[tuple[str, str], set[str]]:
    """(flow, message) -> key expressions the subject's policy allows."""
    rules = {r["id"]: r for r in acl["rules"]}
    policy = next(p for p in acl["policies"] if p["subjects"] == [subject])
    out: dict[tuple[str, str], set[str]] = {}
    for rule_id in policy["rules"]:
        r = rules[rule_id]
        assert r["permission"] == "allow"
        for flow in r["flows"]:
            for message in r["messages"]:
                out.setdefault((flow, message), set()).update(r["key_exprs"])
    return out


def test_each_role_may_publish_only_its_own_keys():
    acl = access_control(Keys("s"), [(0, 0), (1, 2)], routers=["b"])
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert {s["id"]: s["cert_common_names"] for s in acl["subjects"]} == {
        "agents 0-0": ["agent-0"], "agents 1-2": ["agent-1"], "world": ["world"], "operator": ["operator"],
        "router b": ["router-b"]}
    batched = _rights(acl, "agents 1-2")
    assert batched[("ingress", "put")] == {f"zf/s/agent/{i}/{k}" for i in (1, 2) for k in ("share", "status")} | {
        f"zf/s/vehicle/{i}/{k}" for i in (1, 2) for k in ("cmd", "mavlink_cmd", "reported", "camera_jpeg",
                                                     "detections")} | {
        "zf/s/batch/1-2/cmd", "zf/s/batch/1-2/share"}
    assert batched[("ingress", "liveliness_token")] == {"zf/s/agent/1", "zf/s/agent/2"}
    assert "zf/s/vehicle/0/state" not in batched[("egress", "put")]  # nobody else's vehicle
    assert {"zf/s/vehicle/1/state", "zf/s/batch/1-2/state", "zf/s/agent/*/share"} <= batched[("egress", "put")]
    world = _rights(acl, "world")
    assert "zf/s/vehicle/*/reported" in world[("egress", "put")]  # external vehicles: the agents' own reports
    assert not any(k.endswith("/ops/**") or "/agent/" in k for k in world[("ingress", "put")])
    assert _rights(acl, "operator")[("ingress", "put")] == {"zf/s/ops/**"}
    # only the operator publishes ops, only the world publishes truth
    for subject in ("agents 0-0", "agents 1-2", "world"):
        assert "zf/s/ops/**" not in _rights(acl, subject)[("ingress", "put")]
    for subject in ("agents 0-0", "agents 1-2", "operator"):
        assert not any("world" in k for k in _rights(acl, subject)[("ingress", "put")])


def test_an_identity_names_the_files_it_lacks(tmp_path):
    (tmp_path / "ca.pem").write_text("x")
    with pytest.raises(FileNotFoundError, match="agent-3.pem, agent-3.key"):
        TlsIdentity.in_folder(tmp_path, "agent-3")
    settings = TlsIdentity.in_folder(tmp_path, "agent-3", must_exist=False).zenoh_settings(listening=False)
    assert settings["transport/link/protocols"] == ["tls"] and settings["transport/link/tls/enable_mtls"] is True
    assert "transport/link/tls/listen_certificate" not in settings
