"""The hosts file of ``orchestrator run --hosts FILE``: the machines a team runs on.

    {
      "router": "tcp/192.0.2.1:17448",
      "hosts": [
        {"name": "h0", "address": "192.0.2.2", "launch": ["ssh", "-T", "lab-pc-0"]},
        {"name": "h1", "address": "192.0.2.3", "launch": ["ip", "netns", "exec", "h1"],
         "python": "/opt/venv/bin/python", "dir": "/var/tmp"}
      ],
      "robots": {"0": "h1"}
    }

``hosts`` (required, at least one): ``name`` (the id rule of robot ids, unique),
``address`` (an IP address or DNS name of that host which every other host and the
orchestrator's host reach: its robots listen there), ``launch`` (the command, run on the
orchestrator's host, that runs its arguments on that host with stdin and stderr passed
through: ``ssh -T HOST``, ``srun -w NODE --``, ``ip netns exec NS``; ``[]``: this machine),
``python`` (the interpreter on that host that has this project installed, default
``python3``), ``dir`` (the folder on that host under which its worker makes its own
folder, default the host's temporary folder). ``router`` (optional; ``--router`` wins): the
router's listen endpoint, an address of this machine the hosts reach. ``robots``
(optional): robot id -> host name; every other robot is placed round robin: the robot at
index i of the topology on host i mod H (H hosts, in the file's order). Unknown keys are
errors. The format is documented in docs/orchestrator.md ("Several hosts").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from agent import keys
from agent.files import read_json_file

MAX_BYTES = 1 << 20
_HOST_KEYS = {"name", "address", "launch", "python", "dir"}
_TOP_KEYS = {"router", "hosts", "robots"}


class HostsError(ValueError):
    """A hosts file that cannot be used; the message is one line naming the file."""


@dataclass(frozen=True)
class Host:
    """One machine of the run and how its worker is started there."""

    name: str
    address: str
    launch: tuple[str, ...] = ()
    python: str = "python3"
    dir: str | None = None

    def worker_command(self) -> list[str]:
        """The command, run on the orchestrator's host, that starts this host's worker."""
        return [*self.launch, self.python, "-m", "orchestrator.worker"]


@dataclass(frozen=True)
class HostsFile:
    """A checked hosts file: its hosts, the router endpoint it names, the explicit places."""

    source: str
    hosts: tuple[Host, ...]
    router: str | None = None
    robots: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    def names(self) -> list[str]:
        return [h.name for h in self.hosts]

    def host(self, name: str) -> Host:
        return next(h for h in self.hosts if h.name == name)

    def place(self, ids: Sequence[str]) -> dict[str, str]:
        """Robot id -> host name: ``robots`` where it names one, else round robin by index.
        HostsError (one line) for a robot the topology lacks."""
        unknown = sorted(set(self.robots) - set(ids))
        if unknown:
            raise HostsError(
                f"hosts file {self.source}: robot(s) {unknown} are not in the topology"
            )
        n = len(self.hosts)
        return {rid: self.robots.get(rid, self.hosts[i % n].name) for i, rid in enumerate(ids)}


def _fail(source: str, what: str) -> HostsError:
    return HostsError(f"hosts file {source}: {what}")


def _strings(value: Any) -> bool:
    return isinstance(value, list) and all(isinstance(x, str) and x for x in value)


def _host(source: str, k: int, entry: Any) -> Host:
    if not isinstance(entry, dict):
        raise _fail(source, f"hosts[{k}] must be an object with name and address")
    extra = sorted(set(entry) - _HOST_KEYS)
    if extra:
        raise _fail(source, f"hosts[{k}]: unknown key(s) {extra} (known: {sorted(_HOST_KEYS)})")
    name, address = entry.get("name"), entry.get("address")
    if not keys.is_id(name):
        raise _fail(source, f"hosts[{k}]: name {name!r} must match {keys.ID_PATTERN.pattern}")
    if not isinstance(address, str) or not address or any(c in address for c in "/ "):
        raise _fail(source, f"host {name!r}: address {address!r} must be an IP address or name")
    launch = entry.get("launch", [])
    if not (launch == [] or _strings(launch)):
        raise _fail(source, f"host {name!r}: launch must be a list of strings (a command)")
    python, where = entry.get("python", "python3"), entry.get("dir")
    if not isinstance(python, str) or not python:
        raise _fail(source, f"host {name!r}: python must be a command name or path")
    if where is not None and (not isinstance(where, str) or not where):
        raise _fail(source, f"host {name!r}: dir must be a folder path")
    return Host(str(name), address, tuple(launch), python, where)


def parse(data: Any, source: str) -> HostsFile:
    """A hosts file's JSON value, checked (HostsError: one line)."""
    if not isinstance(data, dict):
        raise _fail(source, "must be a JSON object with a 'hosts' list")
    extra = sorted(set(data) - _TOP_KEYS)
    if extra:
        raise _fail(source, f"unknown key(s) {extra} (known: {sorted(_TOP_KEYS)})")
    entries = data.get("hosts")
    if not isinstance(entries, list) or not entries:
        raise _fail(source, "'hosts' must be a non-empty list of hosts")
    hosts = tuple(_host(source, k, e) for k, e in enumerate(entries))
    names = [h.name for h in hosts]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise _fail(source, f"host name(s) {twice} are listed more than once")
    router = data.get("router")
    if router is not None and not isinstance(router, str):
        raise _fail(source, "'router' must be an endpoint like tcp/192.0.2.1:17448")
    robots = data.get("robots", {})
    if not isinstance(robots, dict) or not all(isinstance(v, str) for v in robots.values()):
        raise _fail(source, "'robots' must map robot ids to host names")
    for rid, name in robots.items():
        if name not in names:
            raise _fail(
                source,
                f"robot {rid!r} is placed on host {name!r}, which the file does not list "
                f"(hosts: {', '.join(names)})",
            )
    return HostsFile(source, hosts, router, MappingProxyType(dict(robots)))


def load(path: str | Path) -> HostsFile:
    """Read and check a hosts file (HostsError: one line naming the file)."""
    try:
        data = read_json_file(path, MAX_BYTES)
    except (OSError, ValueError) as exc:
        raise _fail(str(path), str(exc).splitlines()[0] if str(exc) else "unreadable") from None
    return parse(data, str(path))
