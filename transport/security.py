"""A secure swarm's Zenoh settings: mutual TLS with one certificate per process (TlsIdentity) and the router's
access control, default deny, that lets each certificate publish and read only what its role does (DESIGN.md keys).

Roles by certificate common name: `agent-<first>` (the process of agents first..last: their union of rights),
`world`, `operator` (the supervisor, its recorder and the ops verbs) and `router-<name>` (a linked router: all).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from transport.keys import Keys

OPERATOR_CN, WORLD_CN = "operator", "world"


def agent_cn(first_agent: int) -> str:
    """The certificate of the process that runs agents first..last."""
    return f"agent-{first_agent}"


def router_cn(name: str) -> str:
    return f"router-{name}"


@dataclass(frozen=True)
class TlsIdentity:
    """Where a process's certificate, its private key and the swarm's CA are (PEM files)."""

    ca_pem: str
    cert_pem: str
    key_pem: str

    @classmethod
    def in_folder(cls, folder: str | Path, common_name: str, must_exist: bool = True) -> "TlsIdentity":
        """DIR/ca.pem, DIR/<cn>.pem, DIR/<cn>.key (`zenflock keys`); FileNotFoundError naming what is missing."""
        folder = Path(folder).resolve()
        identity = cls(str(folder / "ca.pem"), str(folder / f"{common_name}.pem"), str(folder / f"{common_name}.key"))
        missing = [p for p in (identity.ca_pem, identity.cert_pem, identity.key_pem)
                   if must_exist and not Path(p).is_file()]
        if missing:
            raise FileNotFoundError(f"keys folder {folder}: no {', '.join(Path(p).name for p in missing)} "
                                    f"(make them with `zenflock keys`)")
        return identity

    def zenoh_settings(self, listening: bool) -> dict[str, object]:
        """Zenoh config entries (path -> value): TLS links only, mutual authentication, this certificate."""
        tls = "transport/link/tls/"
        settings: dict[str, object] = {
            "transport/link/protocols": ["tls"],
            tls + "root_ca_certificate": self.ca_pem,
            tls + "enable_mtls": True,
            tls + "connect_certificate": self.cert_pem,
            tls + "connect_private_key": self.key_pem,
            # certificates name roles, not hosts: the CA's signature is the check (the ACL matches the role)
            tls + "verify_name_on_connect": False,
        }
        if listening:
            settings[tls + "listen_certificate"] = self.cert_pem
            settings[tls + "listen_private_key"] = self.key_pem
        return settings


_ALL_MESSAGES = ["put", "delete", "declare_subscriber", "query", "declare_queryable", "reply", "liveliness_token",
                 "declare_liveliness_subscriber", "liveliness_query"]


def _rule(rule_id: str, flow: str, messages: list[str], key_exprs: list[str]) -> dict:
    return {"id": rule_id, "permission": "allow", "flows": [flow], "messages": messages, "key_exprs": key_exprs}


def _role_rules(name: str, publishes: list[str], reads: list[str], tokens: list[str]) -> list[dict]:
    rules = [_rule(f"{name} publishes", "ingress", ["put"], publishes),
             _rule(f"{name} subscribes", "ingress", ["declare_subscriber"], reads),
             _rule(f"{name} receives", "egress", ["put"], reads)]
    if tokens:
        rules.append(_rule(f"{name} is alive", "ingress", ["liveliness_token"], tokens))
    return [r for r in rules if r["key_exprs"]]


def access_control(keys: Keys, agent_spans: list[tuple[int, int]], routers: list[str] = ()) -> dict:
    """The router's `access_control` block for a swarm whose agent processes run the agents first..last of each span:
    default deny; agent processes publish their own agents' share, status and commands (and their batch's keys),
    declare their own liveliness tokens and read shares, ops, the clock and their own vehicles; the world alone
    publishes vehicle state, sense, camera, batch state and world/*; only the operator publishes ops/*."""
    p = keys.prefix
    everyone_live = [f"{p}/agent/*"]
    rules = [
        _rule("liveliness is watched", "ingress", ["declare_liveliness_subscriber", "liveliness_query"], everyone_live),
        _rule("liveliness is told", "egress", ["liveliness_token", "reply"], everyone_live),
        _rule("subscribers are told", "egress", ["declare_subscriber"], [f"{p}/**"]),
    ]
    subjects, policies = [], []
    common = [r["id"] for r in rules]

    def role(name: str, cn: str, publishes: list[str], reads: list[str], tokens: list[str] = ()) -> None:
        own = _role_rules(name, publishes, reads, list(tokens))
        rules.extend(own)
        subjects.append({"id": name, "cert_common_names": [cn]})
        policies.append({"id": f"{name} policy", "rules": common + [r["id"] for r in own], "subjects": [name]})

    for first, last in agent_spans:
        ids = range(first, last + 1)
        publishes = [f"{p}/agent/{i}/{kind}" for i in ids for kind in ("share", "status")]
        publishes += [f"{p}/vehicle/{i}/{kind}" for i in ids
                      for kind in ("cmd", "mavlink_cmd", "reported", "camera_jpeg", "detections")]  # camera_jpeg: own cameras
        publishes += [keys.batch_cmd(first, last), keys.batch_share(first, last)] if last > first else []
        reads = [f"{p}/agent/*/share", f"{p}/batch/*/share", f"{p}/ops/**", keys.world_clock()]
        reads += [f"{p}/vehicle/{i}/{kind}" for i in ids for kind in ("state", "sense", "camera")]
        reads += [keys.batch_state(first, last)] if last > first else []
        role(f"agents {first}-{last}", agent_cn(first), publishes, reads, [keys.agent_alive(i) for i in ids])
    role("world", WORLD_CN, [f"{p}/world/**", f"{p}/vehicle/*/state", f"{p}/vehicle/*/sense",
                             f"{p}/vehicle/*/camera", f"{p}/batch/*/state"],
         [f"{p}/vehicle/*/cmd", f"{p}/vehicle/*/reported", f"{p}/batch/*/cmd", f"{p}/ops/**"])
    role("operator", OPERATOR_CN, [f"{p}/ops/**"], [f"{p}/**"])
    for name in routers:  # a linked router forwards for its own host's processes, whose rights its own ACL checks
        rules.append(_rule(f"router {name} in", "ingress", _ALL_MESSAGES, [f"{p}/**"]))
        rules.append(_rule(f"router {name} out", "egress", _ALL_MESSAGES, [f"{p}/**"]))
        subjects.append({"id": f"router {name}", "cert_common_names": [router_cn(name)]})
        policies.append({"id": f"router {name} policy", "rules": [f"router {name} in", f"router {name} out"],
                         "subjects": [f"router {name}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}
