"""Per-run credentials: a run CA, and a certificate and key for every robot and the router.

Made with the `cryptography` library (no hand-written crypto) when a run starts, under
``runs/<run-id>/credentials/``::

    owner.json                     who made them: {"pid", "start_ticks", "keep"}, the
                                   orchestrator's process and --keep-credentials (written first)
    ca.pem                         the run's CA certificate (its private key is never written:
                                   it lives in memory while the certificates are signed)
    orchestrator.pem, .key         CN "orchestrator" (the router)
    robots/<id>.pem, <id>.key      CN "robot-<id>" (agent/security.py robot_cn)
    hosts/<name>.pem, <name>.key   CN "host-<name>": a host's worker (--hosts)

Keys are EC P-256, PKCS#8 PEM, mode 0600 (written through os.open with that mode). Each
certificate names what its holder is reached at (subjectAltName, an IP entry for an
address, a DNS entry for a name): ``localhost`` and ``127.0.0.1``, plus `reached_at` its
endpoint: for a robot with an ``endpoint`` on another host, that host; for the router, the
``--router`` host (and, for an unspecified address such as 0.0.0.0, this host's names and
addresses); under --netns every address of the robot (its link addresses and its hub
address) and the router's hub address. They are valid from a minute before
the run to ``valid_s`` after it (the plan's ready and run deadlines plus a margin, or a
day with ``--keep-credentials``).
`remove_keys` deletes every private key when the run ends, unless the user keeps them
(``--keep-credentials``, for robots started by hand on other hosts:
``orchestrator credentials RUN-DIR ROBOT`` prints the flags they need). A run killed before
it could (SIGKILL) leaves its keys: `sweep_stale_keys` deletes the keys of every run whose
owner.json names an orchestrator that is gone and no ``keep``; ``orchestrator cleanup`` and
the start of every run (orchestrator/rundir.py) call it on their runs directory.
"""

from __future__ import annotations

import datetime
import ipaddress
import json
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from agent.security import ORCHESTRATOR_CN, host_cn, robot_cn

LOCAL_NAMES = ("localhost", "127.0.0.1")


@dataclass(frozen=True)
class Credential:
    cert: Path
    key: Path


@dataclass(frozen=True)
class RunCredentials:
    """Where a run's credentials are (or will be: `paths` works before `make`)."""

    root: Path

    @property
    def ca(self) -> Path:
        return self.root / "ca.pem"

    @property
    def orchestrator(self) -> Credential:
        return Credential(self.root / "orchestrator.pem", self.root / "orchestrator.key")

    def robot(self, rid: str) -> Credential:
        return Credential(self.root / "robots" / f"{rid}.pem", self.root / "robots" / f"{rid}.key")

    def host(self, name: str) -> Credential:
        """Host ``name``'s worker (orchestrator/worker.py: ``--hosts``)."""
        return Credential(self.root / "hosts" / f"{name}.pem", self.root / "hosts" / f"{name}.key")

    @property
    def owner(self) -> Path:
        return self.root / "owner.json"

    def keys(self) -> list[Path]:
        """The private keys present now, the copies in the run's robot bundles included
        (orchestrator/bundle.py)."""
        found = [self.orchestrator.key] + sorted((self.root / "robots").glob("*.key"))
        found += sorted((self.root / "hosts").glob("*.key"))
        found += sorted(self.root.parent.glob("bundles/*/robot.key"))
        return [p for p in found if p.exists()]


def reached_at(endpoint: str | None) -> list[str]:
    """The names and addresses, beyond `LOCAL_NAMES`, that a process listening on
    ``endpoint`` (``tls/host:port``, ``tcp/...`` or ``host:port``) is dialled at: its host;
    for an unspecified address (``0.0.0.0``, ``::``: every interface) also this host's name,
    its fully qualified name and the addresses they resolve to. [] for `LOCAL_NAMES` or None."""
    if endpoint is None:
        return []
    host = endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")
    if not host or host in LOCAL_NAMES:
        return []
    try:
        unspecified = ipaddress.ip_address(host).is_unspecified
    except ValueError:
        unspecified = False
    names = [host]
    if unspecified:
        import socket

        names += [socket.gethostname(), socket.getfqdn()]
        try:
            infos = socket.getaddrinfo(socket.gethostname(), None)
        except OSError:
            infos = []
        names += [str(info[4][0]) for info in infos]
    return [n for n in dict.fromkeys(names) if n and n not in LOCAL_NAMES]


def _name(cn: str):
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    return x509.Name([x509.NameAttribute(NameOID.COMMON_NAME, cn)])


def _san(hosts: Iterable[str]):
    from cryptography import x509

    names: list[x509.GeneralName] = []
    for h in dict.fromkeys(hosts):
        try:
            names.append(x509.IPAddress(ipaddress.ip_address(h)))
        except ValueError:
            names.append(x509.DNSName(h))
    return x509.SubjectAlternativeName(names)


def write_file(path: str | Path, data: bytes, mode: int = 0o600) -> None:
    """Write ``data`` to ``path`` created with ``mode`` (0o600 by default: a private key's),
    and set that mode also when the file existed."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as f:
        f.write(data)
    os.chmod(path, mode)


def _write_key(path: Path, key) -> None:
    from cryptography.hazmat.primitives import serialization

    data = key.private_bytes(
        serialization.Encoding.PEM,
        serialization.PrivateFormat.PKCS8,
        serialization.NoEncryption(),
    )
    write_file(path, data)


def make(
    root: str | Path,
    robots: Iterable[str],
    hosts: Mapping[str, Iterable[str]] | None = None,
    valid_s: float = 3600.0,
    router_hosts: Iterable[str] = (),
    keep: bool = False,
    workers: Mapping[str, Iterable[str]] | None = None,
) -> RunCredentials:
    """Create the CA, the orchestrator's and every robot's certificate and key under
    ``root``; ``hosts[rid]``: extra names robot ``rid`` is reached at (another host, its
    --netns addresses), ``router_hosts``: the router's (its --netns hub address); ``keep``:
    the keys outlive this process (--keep-credentials: `sweep_stale_keys` leaves them);
    ``workers[name]``: the names host ``name``'s worker is reached at (``--hosts``)."""
    creds = RunCredentials(Path(root))
    (creds.root / "robots").mkdir(parents=True, exist_ok=True)
    _write_owner(creds, keep)  # before any key: a run killed while they are written is swept
    now = datetime.datetime.now(datetime.timezone.utc)
    span = (now - datetime.timedelta(minutes=1), now + datetime.timedelta(seconds=valid_s))
    ca_key, ca_name = _make_ca(creds, span)
    _issue(ca_key, ca_name, span, ORCHESTRATOR_CN, creds.orchestrator, router_hosts)
    for rid in robots:
        _issue(ca_key, ca_name, span, robot_cn(rid), creds.robot(rid), (hosts or {}).get(rid, ()))
    if workers:
        (creds.root / "hosts").mkdir(exist_ok=True)
    for name, names in (workers or {}).items():
        _issue(ca_key, ca_name, span, host_cn(name), creds.host(name), names)
    return creds


def _write_owner(creds: RunCredentials, keep: bool) -> None:
    """``owner.json``: which process owns the keys (`sweep_stale_keys` reads it)."""
    from orchestrator.procstate import proc_start_ticks

    pid = os.getpid()
    owner = {"pid": pid, "start_ticks": proc_start_ticks(pid), "keep": bool(keep)}
    creds.owner.write_text(json.dumps(owner) + "\n")


def _make_ca(creds: RunCredentials, span: tuple[Any, Any]) -> tuple[Any, Any]:
    """The run's CA (a fresh P-256 key, valid over ``span``), its certificate written to
    ``ca.pem``; returns its key and name."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec

    ca_key = ec.generate_private_key(ec.SECP256R1())
    ca_name = _name(f"gnnl2 run CA {creds.root.parent.name}")
    ca = (
        x509.CertificateBuilder()
        .subject_name(ca_name)
        .issuer_name(ca_name)
        .public_key(ca_key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(span[0])
        .not_valid_after(span[1])
        .add_extension(x509.BasicConstraints(ca=True, path_length=0), critical=True)
        .add_extension(
            x509.KeyUsage(False, False, False, False, False, True, True, False, False),
            critical=True,
        )
        .sign(ca_key, hashes.SHA256())
    )
    creds.ca.write_bytes(ca.public_bytes(serialization.Encoding.PEM))
    return ca_key, ca_name


def _issue(
    ca_key: Any,
    ca_name: Any,
    span: tuple[Any, Any],
    cn: str,
    where: Credential,
    extra: Iterable[str] = (),
) -> None:
    """One leaf certificate and key (client and server use), signed by the CA, naming this
    host's loopback names and ``extra`` (every address it is reached at)."""
    from cryptography import x509
    from cryptography.hazmat.primitives import hashes, serialization
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import ExtendedKeyUsageOID

    usage = x509.ExtendedKeyUsage(
        [ExtendedKeyUsageOID.SERVER_AUTH, ExtendedKeyUsageOID.CLIENT_AUTH]
    )
    key = ec.generate_private_key(ec.SECP256R1())
    cert = (
        x509.CertificateBuilder()
        .subject_name(_name(cn))
        .issuer_name(ca_name)
        .public_key(key.public_key())
        .serial_number(x509.random_serial_number())
        .not_valid_before(span[0])
        .not_valid_after(span[1])
        .add_extension(x509.BasicConstraints(ca=False, path_length=None), critical=True)
        .add_extension(usage, critical=False)
        .add_extension(_san([*LOCAL_NAMES, *extra]), critical=False)
        .sign(ca_key, hashes.SHA256())
    )
    _write_key(where.key, key)
    where.cert.write_bytes(cert.public_bytes(serialization.Encoding.PEM))


def remove_keys(creds: RunCredentials) -> int:
    """Delete every private key of the run; returns how many were deleted."""
    gone = 0
    for path in creds.keys():
        try:
            path.unlink()
            gone += 1
        except FileNotFoundError:
            pass
    return gone


def owner_gone(creds: RunCredentials) -> bool:
    """The run's owner.json names an orchestrator that is gone and no ``keep`` (False when
    it is alive, kept, or unknown: no readable owner.json)."""
    from orchestrator.procstate import is_alive

    try:
        data = json.loads(creds.owner.read_text())
        pid, ticks, keep = int(data["pid"]), data.get("start_ticks"), bool(data.get("keep"))
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return not keep and not is_alive(pid, ticks if isinstance(ticks, int) else None)


def sweep_stale_keys(runs_dir: str | Path) -> dict[str, int]:
    """Delete the private keys of every run under ``runs_dir`` whose orchestrator is gone
    (`owner_gone`); returns ``{run id: keys deleted}`` for the runs that had any."""
    swept: dict[str, int] = {}
    try:
        owners = sorted(Path(runs_dir).glob("*/credentials/owner.json"))
    except OSError:
        return swept
    for path in owners:
        creds = RunCredentials(path.parent)
        if creds.keys() and owner_gone(creds):
            swept[path.parent.parent.name] = remove_keys(creds)
    return swept


def agent_flags(creds: RunCredentials, rid: str) -> list[str]:
    """The agent flags robot ``rid`` needs for this run's TLS and ACL."""
    c = creds.robot(rid)
    return ["--tls-ca", str(creds.ca), "--tls-cert", str(c.cert), "--tls-key", str(c.key)]
