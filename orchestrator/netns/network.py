"""One network stack per robot: Linux network namespaces, one link per radio link.

``orchestrator run --netns`` (root only) gives every robot its own namespace and the team a
network that can fail link by link (docs/netns.md)::

    gl2-<tag>-<k>    robot k (its index in the topology); in it:
        l<m>         the link to robot m: a veth pair, or a pair of tap devices joined by
                     the relay (orchestrator/netns/relay.py) when the link gets delay or loss;
                     172.16.0.0/12, one /30 per link (link j: .4j+1 on the earlier robot,
                     .4j+2 on the later)
        hub0         the robot's path to the orchestrator's router: a veth into the hub
    gl2-<tag>-hub    a bridge ``br0`` joining every robot's ``hub0`` and the orchestrator
    gl2<tag>         (in the orchestrator's namespace) the orchestrator's end, 10.X.0.1/16;
                     robot k is 10.X.(k+2 >> 8).(k+2 & 255); X is the first of 200..254 not
                     used by any address or route of the orchestrator's namespace

The router stays in the orchestrator's namespace and listens on 10.X.0.1. A robot listens
on its link addresses only (port 7447 in every namespace) and dials its neighbours at theirs,
so its states travel on the link itself: a link taken down is gone (no other path reaches a
link address). Everything the run made is in its namespaces, and deleting them removes every
device in them (the orchestrator's end of the hub veth goes with its peer), so `Network.
destroy` deletes the namespaces. A marker, /run/gnnl2/<tag>.json, names the orchestrator that
owns a tag (pid and start time); `sweep` (run at every --netns start, and by ``orchestrator
cleanup``) deletes the namespaces of every tag whose owner is gone, and stops any process
still in them (by PID, from ``ip netns pids``).
"""

from __future__ import annotations

import ipaddress
import json
import os
import re
import secrets
import shutil
import subprocess
from collections.abc import Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

from orchestrator.procstate import is_alive, proc_start_ticks

PREFIX = "gl2"
MARKERS = Path("/run/gnnl2")
LISTEN_PORT = 7447
LINK_NET = ipaddress.IPv4Network("172.16.0.0/12")
HUB_OCTETS = range(200, 255)
#: link-rate's tbf: a burst of 32 kbit (4 KB: a few of the robots' states) and at most 400 ms
#: of queue before the qdisc drops (a radio's buffer; TCP then retransmits)
TBF_BURST, TBF_LATENCY = "32kbit", "400ms"
_NAME = re.compile(rf"^{PREFIX}-([0-9a-f]{{6}})-(hub|\d+)$")


class NetnsError(RuntimeError):
    """A namespace operation that failed; the message is one line."""


_PROBED: dict[str, str | None] = {}


def unavailable() -> str | None:
    """Why --netns cannot run here (one line), or None when it can: root, iproute2, and a
    namespace that can really be made (a container without CAP_NET_ADMIN cannot)."""
    if os.geteuid() != 0:
        return "--netns needs root (it creates network namespaces and links): run as root"
    if shutil.which("ip") is None or shutil.which("tc") is None:
        return "--netns needs the 'ip' and 'tc' commands (iproute2)"
    if "netns" not in _PROBED:  # once per process: a namespace, a veth pair and a bridge
        probe = f"{PREFIX}-probe-{os.getpid()}"
        steps = [
            ["ip", "netns", "add", probe],
            ["ip", "-n", probe, "link", "add", "name", "pa", "type", "veth", "peer", "name", "pb"],
            ["ip", "-n", probe, "link", "add", "name", "pbr", "type", "bridge"],
        ]
        _PROBED["netns"] = None
        for cmd in steps:
            done = subprocess.run(cmd, capture_output=True, text=True)
            if done.returncode != 0:
                err = (done.stderr.strip().splitlines() or ["failed"])[0]
                what = " ".join(cmd[3:] if cmd[1] == "-n" else cmd[1:3])
                _PROBED["netns"] = f"--netns: 'ip {what}' fails here ({err})"
                break
        subprocess.run(["ip", "netns", "del", probe], capture_output=True)
    return _PROBED["netns"]


def relay_unavailable() -> str | None:
    """Why link-delay and link-loss cannot run here (they need tap devices), or None."""
    if not os.path.exists("/dev/net/tun"):
        return "link-delay and link-loss need /dev/net/tun (tap devices for the relay)"
    return None


def ip(*args: str, batch: str | None = None, netns: str | None = None, tool: str = "ip") -> None:
    """Run ``ip [-n NS] ARGS`` (or ``ip [-n NS] -batch -`` fed ``batch``); NetnsError on failure."""
    cmd = [tool] + (["-n", netns] if netns else [])
    cmd += ["-batch", "-"] if batch is not None else list(args)
    done = subprocess.run(cmd, input=batch, capture_output=True, text=True)
    if done.returncode != 0:
        err = (done.stderr.strip().splitlines() or ["failed"])[0]
        raise NetnsError(f"{' '.join(cmd)}: {err}")


def tc(*args: str, netns: str | None = None) -> None:
    """Run ``tc [-n NS] ARGS``; NetnsError on failure."""
    ip(*args, netns=netns, tool="tc")


def namespaces() -> list[str]:
    """The names of every network namespace (``ip netns list``)."""
    out = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout
    return [line.split()[0] for line in out.splitlines() if line.strip()]


def _link_addrs(j: int) -> tuple[str, str]:
    base = int(LINK_NET.network_address) + 4 * j
    if base + 3 > int(LINK_NET.broadcast_address):
        raise NetnsError(f"too many links for {LINK_NET} ({j + 1})")
    return str(ipaddress.IPv4Address(base + 1)), str(ipaddress.IPv4Address(base + 2))


def _used_networks() -> list[ipaddress.IPv4Network]:
    used: list[ipaddress.IPv4Network] = []
    for cmd in (["ip", "-4", "-o", "addr"], ["ip", "-4", "route"]):
        out = subprocess.run(cmd, capture_output=True, text=True).stdout
        for word in out.split():
            if "." not in word:
                continue
            try:
                net = ipaddress.IPv4Network(word, strict=False)
            except ValueError:
                continue
            if net.prefixlen > 0:  # not the default route
                used.append(net)
    return used


def hub_free(x: int) -> bool:
    """Whether 10.X.0.0/16 meets no address or route of this namespace."""
    net = ipaddress.IPv4Network(f"10.{x}.0.0/16")
    return not any(net.overlaps(u) for u in _used_networks())


def free_hub_octet() -> int:
    """The first X in 200..254 such that 10.X.0.0/16 meets no address or route here."""
    used = _used_networks()
    for x in HUB_OCTETS:
        net = ipaddress.IPv4Network(f"10.{x}.0.0/16")
        if not any(net.overlaps(u) for u in used):
            return x
    raise NetnsError("no free 10.X.0.0/16 (X in 200..254) for the hub network")


@contextmanager
def _locked() -> Iterator[None]:
    """One run at a time between "is the hub network free" and taking it."""
    import fcntl

    MARKERS.mkdir(parents=True, exist_ok=True)
    with open(MARKERS / ".lock", "w") as fh:
        fcntl.flock(fh, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh, fcntl.LOCK_UN)


@dataclass(frozen=True)
class Layout:
    """Names and addresses of one run's network (pure data: nothing is created)."""

    ids: tuple[str, ...]
    links: tuple[tuple[str, str], ...]
    tag: str
    hub_octet: int
    relayed: frozenset[tuple[str, str]] = frozenset()  # links made of two taps and the relay

    @classmethod
    def plan(
        cls,
        ids: Sequence[str],
        links: Iterable[tuple[str, str]],
        relayed: Iterable[tuple[str, str]] = (),
        tag: str | None = None,
        hub_octet: int | None = None,
    ) -> Layout:
        links = tuple(links)
        key = {frozenset(link): link for link in links}
        return cls(
            ids=tuple(ids),
            links=links,
            tag=tag or secrets.token_hex(3),
            hub_octet=free_hub_octet() if hub_octet is None else hub_octet,
            relayed=frozenset(key[frozenset(link)] for link in relayed),
        )

    # -- names ----------------------------------------------------------------------------
    # built once: every name, address and batch line looks robots and links up here
    @cached_property
    def _index(self) -> dict[str, int]:
        return {rid: k for k, rid in enumerate(self.ids)}

    @cached_property
    def _link_of(self) -> dict[frozenset[str], int]:
        return {frozenset(link): j for j, link in enumerate(self.links)}

    @cached_property
    def _neighbours(self) -> dict[str, list[str]]:
        out: dict[str, list[str]] = {rid: [] for rid in self.ids}
        for a, b in self.links:
            out[a].append(b)
            out[b].append(a)
        return out

    def ns(self, rid: str) -> str:
        return f"{PREFIX}-{self.tag}-{self._index[rid]}"

    @property
    def hub(self) -> str:
        return f"{PREFIX}-{self.tag}-hub"

    @property
    def host_dev(self) -> str:
        return f"{PREFIX}{self.tag}"

    def dev(self, rid: str, neighbour: str) -> str:
        """The device in ``rid``'s namespace that is its link to ``neighbour``."""
        return f"l{self._index[neighbour]}"

    def all_namespaces(self) -> list[str]:
        return [self.hub] + [self.ns(rid) for rid in self.ids]

    # -- addresses ------------------------------------------------------------------------
    @property
    def router_addr(self) -> str:
        return f"10.{self.hub_octet}.0.1"

    def hub_addr(self, rid: str) -> str:
        k = self._index[rid] + 2
        return f"10.{self.hub_octet}.{k >> 8}.{k & 255}"

    def link_index(self, a: str, b: str) -> int:
        try:
            return self._link_of[frozenset((a, b))]
        except KeyError:
            raise KeyError(f"no link {a}-{b}") from None

    def addr(self, rid: str, neighbour: str) -> str:
        """``rid``'s address on its link to ``neighbour``."""
        j = self.link_index(rid, neighbour)
        first, second = _link_addrs(j)
        return first if self.links[j][0] == rid else second

    def listen(self, rid: str) -> list[str]:
        """The host:port pairs robot ``rid`` listens on: one per link."""
        return [f"{self.addr(rid, n)}:{LISTEN_PORT}" for n in self._neighbours[rid]]

    def dial(self, rid: str, neighbour: str) -> str:
        """Where ``rid`` reaches ``neighbour``: the neighbour's address on their link."""
        return f"{self.addr(neighbour, rid)}:{LISTEN_PORT}"

    def hosts(self, rid: str) -> list[str]:
        """Every address robot ``rid`` is reached at (its certificate names them)."""
        return [h.rsplit(":", 1)[0] for h in self.listen(rid)] + [self.hub_addr(rid)]

    def exec_prefix(self, rid: str) -> list[str]:
        """The command prefix that starts a process in robot ``rid``'s namespace."""
        return ["ip", "netns", "exec", self.ns(rid)]

    # -- the ip batches that build it -------------------------------------------------------
    # -- link-layer addresses: fixed, so every neighbour entry can be written in advance --
    def mac(self, rid: str, neighbour: str | None = None) -> str:
        """The MAC of ``rid``'s device to ``neighbour`` (None: its hub0); locally
        administered, unique on each segment (a link, or the hub)."""
        if neighbour is None:
            n = (1 << 32) | self._index[rid]
        else:
            j = self.link_index(rid, neighbour)
            n = 2 * j + (0 if self.links[j][0] == rid else 1)
        return "02:" + ":".join(f"{(n >> s) & 255:02x}" for s in (32, 24, 16, 8, 0))

    @property
    def router_mac(self) -> str:
        return "02:01:ff:ff:ff:ff"

    def neigh(self, rid: str, neighbour: str) -> str:
        """The permanent neighbour entry ``rid`` holds for ``neighbour`` on their link."""
        return (
            f"neigh replace {self.addr(neighbour, rid)} lladdr {self.mac(neighbour, rid)} "
            f"dev {self.dev(rid, neighbour)} nud permanent"
        )

    # -- the ip batches that build it -------------------------------------------------------
    #
    # Every neighbour entry is permanent and written here: the kernel's neighbour table is one
    # for all namespaces, and its dynamic entries are capped at gc_thresh3 (1,024 by default)
    # in all; a 100-robot team (433 links, two ends each, and the hub) overflowed it ("neighbor
    # table overflow", connections that never open), while permanent entries are not counted.
    # IPv6 is off on every device (addrgenmode none: no link-local address, no ND traffic).
    def root_batch(self) -> str:
        """Namespaces, the hub veths and every veth link, made from the orchestrator's
        namespace (``ip -batch``); tap links are made by the relay."""
        lines = [f"netns add {n}" for n in self.all_namespaces()]
        lines.append(
            f"link add name {self.host_dev} address {self.router_mac} type veth peer name host "
            f"netns {self.hub}"
        )
        for rid in self.ids:
            k = self._index[rid]
            lines.append(
                f"link add name hub0 netns {self.ns(rid)} address {self.mac(rid)} type veth "
                f"peer name r{k} netns {self.hub}"
            )
        for a, b in self.links:
            if (a, b) in self.relayed:
                continue
            lines.append(
                f"link add name {self.dev(a, b)} netns {self.ns(a)} address {self.mac(a, b)} "
                f"type veth peer name {self.dev(b, a)} netns {self.ns(b)} address "
                f"{self.mac(b, a)}"
            )
        lines += [
            f"link set {self.host_dev} addrgenmode none",
            f"addr add {self.router_addr}/16 dev {self.host_dev}",
            f"link set {self.host_dev} up",
        ]
        lines += [
            f"neigh replace {self.hub_addr(rid)} lladdr {self.mac(rid)} dev {self.host_dev} "
            "nud permanent"
            for rid in self.ids
        ]
        return "\n".join(lines) + "\n"

    def hub_batch(self) -> str:
        lines = ["link add br0 type bridge", "link set br0 addrgenmode none", "link set br0 up"]
        ports = ["host"] + [f"r{self._index[rid]}" for rid in self.ids]
        for port in ports:
            lines += [f"link set {port} addrgenmode none", f"link set {port} master br0 up"]
        return "\n".join(lines) + "\n"

    def robot_batch(self, rid: str) -> str:
        lines = [
            "link set lo up",
            "link set hub0 addrgenmode none",
            f"addr add {self.hub_addr(rid)}/16 dev hub0",
            "link set hub0 up",
            f"neigh replace {self.router_addr} lladdr {self.router_mac} dev hub0 nud permanent",
        ]
        for n in self._neighbours[rid]:
            dev = self.dev(rid, n)
            if self.links[self.link_index(rid, n)] in self.relayed:  # a tap: no MAC yet
                lines.append(f"link set {dev} address {self.mac(rid, n)}")
            lines += [
                f"link set {dev} addrgenmode none",
                f"addr add {self.addr(rid, n)}/30 dev {dev}",
                f"link set {dev} up",
                self.neigh(rid, n),
            ]
        return "\n".join(lines) + "\n"

    def to_dict(self) -> dict[str, object]:
        """For summary.json and the run directory (network.json)."""
        return {
            "tag": self.tag,
            "hub": self.hub,
            "router": self.router_addr,
            "robots": {
                rid: {"netns": self.ns(rid), "hub": self.hub_addr(rid), "listen": self.listen(rid)}
                for rid in self.ids
            },
            "links": [
                {
                    "ends": [a, b],
                    "kind": "tap+relay" if (a, b) in self.relayed else "veth",
                    "devices": [self.dev(a, b), self.dev(b, a)],
                    "addresses": [self.addr(a, b), self.addr(b, a)],
                }
                for a, b in self.links
            ],
        }


# -- ownership markers and the sweep ----------------------------------------------------------


def _marker(tag: str) -> Path:
    return MARKERS / f"{tag}.json"


def write_marker(tag: str, run_id: str) -> None:
    MARKERS.mkdir(parents=True, exist_ok=True)
    pid = os.getpid()
    data = {"pid": pid, "start_ticks": proc_start_ticks(pid), "run_id": run_id}
    _marker(tag).write_text(json.dumps(data))


def _owner_alive(tag: str) -> bool:
    try:
        data = json.loads(_marker(tag).read_text())
        return is_alive(int(data["pid"]), data.get("start_ticks"))
    except (OSError, ValueError, KeyError, TypeError):
        return False


def pids_in(names: Iterable[str]) -> list[int]:
    """The processes whose network namespace is one of ``names`` (what ``ip netns pids``
    finds, for all of them in one pass over /proc)."""
    from orchestrator.netns.nsenter import NETNS_DIR

    wanted = set()
    for name in names:
        try:
            st = os.stat(NETNS_DIR / name)
            wanted.add((st.st_dev, st.st_ino))
        except OSError:
            continue
    found: list[int] = []
    if not wanted:
        return found
    me = os.getpid()
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == me:
            continue
        try:
            st = os.stat(f"/proc/{entry}/ns/net")
        except OSError:
            continue
        if (st.st_dev, st.st_ino) in wanted:
            found.append(int(entry))
    return found


def wait_empty(names: Sequence[str], grace_s: float) -> None:
    """Give what still runs in ``names`` (robots started by hand) up to ``grace_s`` to exit."""
    import time

    deadline = time.monotonic() + grace_s
    while pids_in(names) and time.monotonic() < deadline:
        time.sleep(0.05)  # deliberate: polling processes that are not our children


def delete(names: Iterable[str]) -> list[str]:
    """Delete namespaces ``names`` in one ``ip -batch``, first SIGKILLing by PID what still
    runs in them (a robot started by hand, or one a SIGKILLed run left). Returns the
    namespaces that are gone now."""
    names = list(names)
    for pid in pids_in(names):
        try:
            os.kill(pid, 9)
        except ProcessLookupError:
            pass
    if names:
        batch = "".join(f"netns del {n}\n" for n in names)
        subprocess.run(["ip", "-force", "-batch", "-"], input=batch, capture_output=True, text=True)
    present = set(namespaces())
    return [n for n in names if n not in present]


def sweep(everything: bool = False) -> list[str]:
    """Delete what runs whose orchestrator is gone left behind (``everything``: every run's,
    live ones too); returns the namespaces deleted."""
    tags: dict[str, list[str]] = {}
    for name in namespaces():
        m = _NAME.fullmatch(name)
        if m:
            tags.setdefault(m.group(1), []).append(name)
    gone: list[str] = []
    for tag, names in sorted(tags.items()):
        if everything or not _owner_alive(tag):
            subprocess.run(["ip", "link", "del", f"{PREFIX}{tag}"], capture_output=True)
            gone += delete(names)
            _marker(tag).unlink(missing_ok=True)
    if MARKERS.is_dir():  # markers of runs that left no namespace
        for path in MARKERS.glob("*.json"):
            if path.stem not in tags and (everything or not _owner_alive(path.stem)):
                path.unlink(missing_ok=True)
    return gone


@dataclass
class Network:
    """A run's network, made from its `Layout` and removed on every exit path; links that
    get delay or loss are carried by the relay (orchestrator/netns/relay.py), started here."""

    layout: Layout
    run_id: str
    seed: int = 0
    relay_output: Path | None = None
    made: list[str] = field(default_factory=list)
    relay: Any = None  # orchestrator.netns.relay.RelayProcess, when a link is relayed
    relay_stats: dict[str, Any] = field(default_factory=dict)

    def create(self) -> None:
        """Namespaces, devices, the relay's taps, addresses; up."""
        lay = self.layout
        write_marker(lay.tag, self.run_id)  # first: a crash from here on is swept
        with _locked():  # another run may have taken the hub network since this one planned
            if not hub_free(lay.hub_octet):
                raise NetnsError(
                    f"10.{lay.hub_octet}.0.0/16 was taken (by another --netns run?) after this "
                    "run was planned: run it again"
                )
            self.made = lay.all_namespaces()
            ip(batch=lay.root_batch())
        ip(batch=lay.hub_batch(), netns=lay.hub)
        relayed = [link for link in lay.links if link in lay.relayed]
        if relayed:
            from orchestrator.netns.relay import RelayProcess

            specs = [
                {
                    "id": lay.link_index(a, b),
                    "a": [lay.ns(a), lay.dev(a, b)],
                    "b": [lay.ns(b), lay.dev(b, a)],
                }
                for a, b in relayed
            ]
            out = self.relay_output or Path(os.devnull)
            self.relay = RelayProcess(specs, self.seed, out)
        for rid in lay.ids:
            ip(batch=lay.robot_batch(rid), netns=lay.ns(rid))

    def set_link(self, a: str, b: str, up: bool) -> None:
        """Take link a-b down (both ends) or bring it back up."""
        lay = self.layout
        state = "up" if up else "down"
        for x, y in ((a, b), (b, a)):  # a link set down flushes its neighbour entries
            todo = f"link set {lay.dev(x, y)} {state}\n" + (lay.neigh(x, y) + "\n" if up else "")
            ip(batch=todo, netns=lay.ns(x))

    def set_rate(self, a: str, b: str, rate: str | None) -> None:
        """Shape both directions of link a-b to ``rate`` (a tbf qdisc), or remove it."""
        lay = self.layout
        for x, y in ((a, b), (b, a)):
            dev = lay.dev(x, y)
            if rate is None:
                tc("qdisc", "del", "dev", dev, "root", netns=lay.ns(x))
            else:
                tc(
                    "qdisc", "replace", "dev", dev, "root", "tbf", "rate", rate,
                    "burst", TBF_BURST, "latency", TBF_LATENCY, netns=lay.ns(x),
                )  # fmt: skip

    def impair(self, a: str, b: str, delay_ms: float, jitter_ms: float, loss: float) -> None:
        """The relay's delay and loss on link a-b (a relayed link: the plan made it so)."""
        if self.relay is None:
            raise NetnsError(f"link {a}-{b} is not relayed")
        self.relay.set(self.layout.link_index(a, b), delay_ms, jitter_ms, loss)

    def destroy(self, grace_s: float = 0.0) -> list[str]:
        """Stop the relay (keeping its counters), give robots started by hand ``grace_s`` to
        exit, delete every namespace of the run (and so every device in them) and its
        marker."""
        if self.relay is not None:
            self.relay_stats = self.relay.close()
            self.relay = None
        present = set(namespaces())
        names = [n for n in self.made if n in present]
        wait_empty(names, grace_s)  # robots started by hand close their own sessions first
        # then the orchestrator's end: a namespace is torn down by the kernel a little after
        # its name is deleted, and its devices with it, so a peer here would linger
        subprocess.run(["ip", "link", "del", self.layout.host_dev], capture_output=True)
        gone = delete(names)
        _marker(self.layout.tag).unlink(missing_ok=True)
        self.made = []
        return gone
