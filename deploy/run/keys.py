"""`zenflock keys`: a swarm's certificate authority and one certificate per process role (transport.security), with
the `cryptography` package: DIR/ca.pem, DIR/<cn>.pem and DIR/<cn>.key, and the swarm's MAVLink 2 signing key
DIR/mavlink-signing.key (32 random bytes as hex); private keys readable by their owner only."""

from __future__ import annotations

import datetime
import ipaddress
import os
from pathlib import Path

from transport.security import OPERATOR_CN, WORLD_CN, agent_cn, router_cn

VALID_DAYS = 365
CA_CN = "zenflock-ca"


def common_names(agents: int, routers: list[str]) -> list[str]:
    """Every certificate a swarm of `agents` robots needs: each agent, the world, the operator, each router."""
    return [agent_cn(i) for i in range(agents)] + [WORLD_CN, OPERATOR_CN] + [router_cn(r) for r in routers]


def _private_file(path: Path, data: bytes) -> None:
    """Written with mode 0600 from the start (never readable by others, not even for a moment)."""
    if path.exists():
        path.unlink()
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "wb") as f:
        f.write(data)


SIGNING_KEY_FILE = "mavlink-signing.key"


def write_signing_key(out: Path) -> Path:
    """A new MAVLink 2 signing key for the swarm (agents.mavlink_signing): out/mavlink-signing.key, mode 0600."""
    import secrets
    out.mkdir(parents=True, exist_ok=True)
    path = out / SIGNING_KEY_FILE
    _private_file(path, (secrets.token_bytes(32).hex() + "\n").encode())
    return path


def write_keys(out: Path, agents: int, routers: list[str] = ("main",)) -> list[str]:
    """A new CA and a certificate per common name in `out` (replacing what was there: rotation); the names."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID, NameOID

    if agents < 1:
        raise ValueError(f"--agents must be >= 1: got {agents}")
    for name in routers:
        if not name or not name.replace("-", "").replace("_", "").isalnum():
            raise ValueError(f"--routers: {name!r} is not a name of letters, digits, - and _")
    out.mkdir(parents=True, exist_ok=True)
    os.chmod(out, 0o700)
    now = datetime.datetime.now(datetime.timezone.utc)
    start, end = now - datetime.timedelta(minutes=5), now + datetime.timedelta(days=VALID_DAYS)
    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, CA_CN)])
    ca = (x509.CertificateBuilder().subject_name(ca_name).issuer_name(ca_name).public_key(ca_key.public_key())
          .serial_number(x509.random_serial_number()).not_valid_before(start).not_valid_after(end)
          .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
          .add_extension(x509.KeyUsage(digital_signature=True, key_cert_sign=True, crl_sign=True,
                                       content_commitment=False, key_encipherment=False, data_encipherment=False,
                                       key_agreement=False, encipher_only=False, decipher_only=False), critical=True)
          .sign(ca_key, hashes.SHA256()))
    (out / "ca.pem").write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    names = common_names(agents, list(routers))
    for cn in names:
        key = ec.generate_private_key(ec.SECP256R1())
        cert = (x509.CertificateBuilder().subject_name(x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)]))
                .issuer_name(ca_name).public_key(key.public_key()).serial_number(x509.random_serial_number())
                .not_valid_before(start).not_valid_after(end)
                .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
                # every process is a TLS client (of its router) and a router also a server: both usages
                .add_extension(x509.ExtendedKeyUsage([ExtendedKeyUsageOID.CLIENT_AUTH,
                                                      ExtendedKeyUsageOID.SERVER_AUTH]), critical=False)
                .add_extension(x509.SubjectAlternativeName([x509.DNSName(cn), x509.DNSName("localhost"),
                                                            x509.IPAddress(ipaddress.ip_address("127.0.0.1"))]),
                               critical=False)
                .sign(ca_key, hashes.SHA256()))
        (out / f"{cn}.pem").write_bytes(cert.public_bytes(serialization.Encoding.PEM))
        _private_file(out / f"{cn}.key", key.private_bytes(serialization.Encoding.PEM,
                                                           serialization.PrivateFormat.PKCS8,
                                                           serialization.NoEncryption()))
    write_signing_key(out)
    return names


def routers_in(folder: Path) -> list[str]:
    """The router names a keys folder has certificates for (router-<name>.pem)."""
    return sorted(p.stem.removeprefix("router-") for p in Path(folder).glob("router-*.pem"))


def keys_verb(out: Path, agents: int, routers: str) -> None:
    """`zenflock keys`: write the folder and say what it holds; a name a certificate cannot take is one line."""
    from deploy.user_errors import UsageError
    try:
        names = write_keys(out, agents, [r.strip() for r in routers.split(",") if r.strip()])
    except ValueError as exc:
        raise UsageError(str(exc)) from None
    print(f"{len(names)} certificates, ca.pem and {SIGNING_KEY_FILE} in {out} (private keys mode 0600)")
