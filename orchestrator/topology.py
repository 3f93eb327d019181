"""A team topology: robots (ids, optional positions and endpoints), undirected links, lambda_2.

`Topology.build` is the one validating constructor of listed links (unknown ids, self-loops,
duplicate links, an empty or disconnected team are `TopologyError`s, one line naming the file
and the problem); `Topology.from_range` computes the links of positions and a radio range
(agent/radio.py, with an optional loss curve), where a disconnected team is valid with a
`TopologyWarning` (a moving team may disconnect for a while). `Topology.without` gives the
topology that survived a fault, which may be disconnected. The file formats are read in
orchestrator/formats.py; see docs/topology.md.
`resolve_topology` turns a bare name (``rgg10``) into the shipped file ``topologies/rgg10.json``.
"""

from __future__ import annotations

import json
import math
import re
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.graphs import geometric_links, lambda2, laplacian_lambda2  # the graph math
from agent.keys import is_id  # one id rule
from agent.radio import LossCurve

ENDPOINT_PATTERN = re.compile(r"^[a-z0-9]+/\S+:\d{1,5}$")
FORMAT = "gnnl2-topology"
#: version 2 adds ``range`` (links from positions) and ``loss``; version-1 files stay valid
FORMAT_VERSION = 2
#: the shipped teams, named by file stem (`resolve_topology`)
SHIPPED_DIR = Path(__file__).resolve().parents[1] / "topologies"


class TopologyError(ValueError):
    """A topology that cannot be used; the message is one line naming the file and problem."""


class TopologyWarning(UserWarning):
    """A valid topology a user should know about (a range file whose team is disconnected);
    the message is one line naming the file."""


@dataclass(frozen=True)
class Robot:
    """One robot: its id, optional position (for pictures) and optional listen endpoint."""

    id: str
    pos: tuple[float, ...] | None = None
    endpoint: str | None = None

    @property
    def host(self) -> str | None:
        """The host of its endpoint (no scheme, port or brackets), or None."""
        if self.endpoint is None:
            return None
        return self.endpoint.split("/", 1)[-1].rsplit(":", 1)[0].strip("[]")

    @property
    def is_remote(self) -> bool:
        """Its endpoint is not on loopback: it runs on another host, started by hand."""
        if self.endpoint is None:
            return False
        host = self.endpoint.split("/", 1)[-1]
        return not host.startswith(("127.", "localhost", "[::1]"))


@dataclass(frozen=True)
class Topology:
    """Robots and undirected links; links are stored once, ordered as in the file. A team
    with a radio ``range`` has the links of its positions under it (`from_range`), and may
    have a ``loss`` curve."""

    robots: tuple[Robot, ...]
    links: tuple[tuple[str, str], ...]
    name: str = ""
    source: str = ""
    meta: Mapping[str, Any] = field(default_factory=dict, compare=False)
    range: float | None = None
    loss: LossCurve | None = None
    #: a team that acts (orchestrator/acting.py): its links are weighted by their length
    #: (agent/radio.py `link_weight` under ``range``): `adjacency` and `lambda2` are the
    #: weighted graph's, what its robots estimate
    weighted: bool = False

    @classmethod
    def build(
        cls,
        robots: Iterable[Robot | str | int],
        links: Iterable[Sequence[str | int]],
        name: str = "",
        source: str = "<memory>",
        meta: Mapping[str, Any] | None = None,
    ) -> Topology:
        """Validate and build; raises `TopologyError` naming ``source`` and the problem."""
        topo = _assemble(robots, links, name, source, meta, check_connected=True)
        return topo

    @classmethod
    def from_range(
        cls,
        robots: Sequence[Robot],
        radius: Any,
        loss: LossCurve | None = None,
        name: str = "",
        source: str = "<memory>",
        meta: Mapping[str, Any] | None = None,
    ) -> Topology:
        """The team of robots at their positions whose links are the pairs closer than
        ``radius`` (agent/graphs.py geometric_links), in robot order. Raises `TopologyError`
        as `build` does, and for a bad range or positions; a disconnected team is valid and
        warns (`TopologyWarning`, one line)."""
        links = _range_links(robots, radius, source)
        topo = _assemble(robots, links, name, source, meta, check_connected=False)
        comps = topo.components()
        if len(comps) > 1:
            warnings.warn(
                TopologyWarning(_disconnected(source, comps) + ": lambda_2 is 0 until links "
                                "join it (valid with a range: a moving team may disconnect)"),
                stacklevel=2,
            )  # fmt: skip
        return Topology(topo.robots, topo.links, name, source, topo.meta, float(radius), loss)

    # -- queries ---------------------------------------------------------------------------
    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(r.id for r in self.robots)

    def robot(self, rid: str) -> Robot:
        for r in self.robots:
            if r.id == rid:
                return r
        raise KeyError(rid)

    def __len__(self) -> int:
        return len(self.robots)

    def neighbors(self, rid: str) -> tuple[str, ...]:
        """Neighbour ids of ``rid`` in the order robots are listed."""
        near = {b for a, b in self.links if a == rid} | {a for a, b in self.links if b == rid}
        return tuple(i for i in self.ids if i in near)

    def remote(self) -> set[str]:
        """Ids of the robots that run on other hosts."""
        return {r.id for r in self.robots if r.is_remote}

    def has_link(self, a: str, b: str) -> bool:
        return (a, b) in self.links or (b, a) in self.links

    def adjacency(self) -> np.ndarray:
        """Symmetric 0/1 adjacency matrix in the order of ``ids`` (float64); a weighted
        team's link weights instead of 1."""
        index = {rid: k for k, rid in enumerate(self.ids)}
        adj = np.zeros((len(self.robots), len(self.robots)))
        for a, b in self.links:
            adj[index[a], index[b]] = adj[index[b], index[a]] = 1.0
        if self.weighted and self.range is not None and len(self.robots):
            from agent.world import weighted_adjacency

            pos = np.array([r.pos for r in self.robots], dtype=np.float64)
            return adj * weighted_adjacency(pos, self.range)
        return adj

    def lambda2(self) -> float:
        """Algebraic connectivity: second-smallest Laplacian eigenvalue (0 if disconnected)."""
        return algebraic_connectivity(self.adjacency())

    def components(self) -> list[list[str]]:
        """Connected components, each in robot order, largest first."""
        return _components(self.ids, self.links)

    def is_connected(self) -> bool:
        return len(self.robots) > 0 and len(self.components()) == 1

    def without(self, lost: Iterable[str]) -> Topology:
        """The topology that survives when ``lost`` robots are gone (not re-validated)."""
        gone = set(lost)
        return Topology(
            robots=tuple(r for r in self.robots if r.id not in gone),
            links=tuple(lk for lk in self.links if lk[0] not in gone and lk[1] not in gone),
            name=self.name,
            source=self.source,
            meta=dict(self.meta),
            range=self.range,
            loss=self.loss,
            weighted=self.weighted,
        )

    def group_lambda2(self, ids: Sequence[str], links: Sequence[tuple[str, str]]) -> float:
        """lambda_2 of the sub-team ``ids`` with these links (weighted for a weighted team)."""
        if not self.weighted:
            return laplacian_lambda2(ids, links)
        sub = self.without([r for r in self.ids if r not in set(ids)])
        return float(max(0.0, sub.lambda2())) if len(sub) > 1 else 0.0

    # -- writing ---------------------------------------------------------------------------
    def to_dict(self, listed: bool = False) -> dict[str, Any]:
        """The documented JSON form (docs/topology.md): a team with a range as its positions
        and ``range`` (and ``loss``), unless ``listed``: then, as every other team, with its
        links listed (the run directory's topology.json, the graph as run)."""
        robots: list[dict[str, Any]] = []
        for r in self.robots:
            entry: dict[str, Any] = {"id": r.id}
            if r.pos is not None:
                entry["pos"] = list(r.pos)
            if r.endpoint is not None:
                entry["endpoint"] = r.endpoint
            robots.append(entry)
        out: dict[str, Any] = {"format": FORMAT, "version": FORMAT_VERSION}
        if self.name:
            out["name"] = self.name
        ranged = self.range is not None and not listed
        if ranged:
            out["range"] = self.range
            if self.loss is not None:
                out["loss"] = self.loss.to_dict()
        out["robots"] = robots
        if not ranged:
            out["links"] = [list(lk) for lk in self.links]
        if self.meta:
            out["meta"] = dict(self.meta)
        return out

    def to_json(self) -> str:
        """Compact, diff-friendly JSON: one robot or link per line."""
        d = self.to_dict()
        lines = ["{"]
        items = list(d.items())
        for k, (key, value) in enumerate(items):
            comma = "," if k < len(items) - 1 else ""
            if key in ("robots", "links") and value:
                inner = ",\n".join("    " + json.dumps(v) for v in value)
                lines.append(f"  {json.dumps(key)}: [\n{inner}\n  ]{comma}")
            else:
                lines.append(f"  {json.dumps(key)}: {json.dumps(value)}{comma}")
        lines.append("}")
        return "\n".join(lines) + "\n"

    def write(self, path: str | Path) -> Path:
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.to_json())
        return path


def algebraic_connectivity(adj: np.ndarray) -> float:
    """lambda_2 of one graph from its adjacency matrix; 0 when disconnected (agent/graphs.py)."""
    return lambda2(adj)


def shipped_topologies() -> list[str]:
    """The names of the shipped teams (``topologies/*.json`` stems), sorted."""
    return sorted(p.stem for p in SHIPPED_DIR.glob("*.json"))


def resolve_topology(arg: str | Path) -> Path:
    """The file a topology argument names: the path itself when it exists or has a folder
    (``./x``, ``a/b.json``); else a bare name of a shipped team (``rgg10`` or
    ``rgg10.json``); an unknown bare name raises `TopologyError` listing the shipped ones."""
    path = Path(arg)
    stem = path.name[:-5] if path.name.endswith(".json") else path.name
    if path.exists():
        return path
    if len(path.parts) != 1 or str(arg) != path.name:
        if stem in shipped_topologies():  # `topologies/rgg10.json` from another folder
            raise TopologyError(
                f"{arg}: no such file (the shipped team is named by itself, from any "
                f"folder: {stem})"
            )
        return path
    shipped = SHIPPED_DIR / f"{stem}.json"
    if stem in shipped_topologies():
        return shipped
    raise TopologyError(
        f"{arg}: no such file, and not a shipped topology (shipped: "
        f"{', '.join(shipped_topologies())})"
    )


def robot_id(value: object, source: str, what: str = "robot id") -> str:
    """Normalise a robot id (ints become their decimal string) or raise `TopologyError`."""
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise TopologyError(f"{source}: {what} {value!r} must be a string or an integer")
    if isinstance(value, int) and not -(10**64) < value < 10**64:
        raise TopologyError(f"{source}: {what} is an integer of over 64 digits")
    rid = str(value)
    if not is_id(rid):
        shown = repr(rid) if len(rid) <= 70 else repr(rid[:60]) + f"... ({len(rid)} characters)"
        raise TopologyError(
            f"{source}: {what} {shown} is not valid (letters, digits, '_' or '-', 1-64 "
            "characters, not starting with '-')"
        )
    return rid


def _components(ids: Sequence[str], links: Iterable[tuple[str, str]]) -> list[list[str]]:
    """Connected components in time linear in robots plus links (one search per component,
    then one pass over ``ids`` puts each robot in its component, in robot order)."""
    near: dict[str, list[str]] = {i: [] for i in ids}
    for a, b in links:
        near[a].append(b)
        near[b].append(a)
    which: dict[str, int] = {}
    count = 0
    for start in ids:
        if start in which:
            continue
        which[start] = count
        stack = [start]
        while stack:
            for nxt in near[stack.pop()]:
                if nxt not in which:
                    which[nxt] = count
                    stack.append(nxt)
        count += 1
    comps: list[list[str]] = [[] for _ in range(count)]
    for rid in ids:
        comps[which[rid]].append(rid)
    comps.sort(key=len, reverse=True)
    return comps


def _short(ids: Sequence[str], limit: int = 6) -> str:
    shown = ", ".join(ids[:limit])
    return "{" + shown + (", ..." if len(ids) > limit else "") + "}"


def _assemble(
    robots: Iterable[Robot | str | int],
    links: Iterable[Sequence[str | int]],
    name: str,
    source: str,
    meta: Mapping[str, Any] | None,
    check_connected: bool,
) -> Topology:
    rs: list[Robot] = []
    seen: set[str] = set()
    for r in robots:
        robot = r if isinstance(r, Robot) else Robot(robot_id(r, source))
        robot_id(robot.id, source)
        if robot.id in seen:
            raise TopologyError(f"{source}: duplicate robot id {robot.id!r}")
        if robot.endpoint is not None and not ENDPOINT_PATTERN.fullmatch(robot.endpoint):
            raise TopologyError(
                f"{source}: robot {robot.id!r} has endpoint {robot.endpoint!r}, expected "
                "'<protocol>/<host>:<port>' such as 'tcp/127.0.0.1:7447'"
            )
        seen.add(robot.id)
        rs.append(robot)
    if not rs:
        raise TopologyError(f"{source}: the team is empty (no robots)")
    if len(rs) < 2:
        raise TopologyError(f"{source}: a team needs at least 2 robots, this one has 1")
    ls: list[tuple[str, str]] = []
    pairs: set[frozenset[str]] = set()
    for k, link in enumerate(links):
        if isinstance(link, (str, bytes)) or len(link) != 2:
            raise TopologyError(f"{source}: link {k} is {link!r}, expected a pair of robot ids")
        a = robot_id(link[0], source, f"link {k} end")
        b = robot_id(link[1], source, f"link {k} end")
        for end in (a, b):
            if end not in seen:
                raise TopologyError(f"{source}: link {a}-{b} names unknown robot {end!r}")
        if a == b:
            raise TopologyError(f"{source}: link {a}-{b} is a self-loop")
        pair = frozenset((a, b))
        if pair in pairs:
            raise TopologyError(f"{source}: duplicate link {a}-{b}")
        pairs.add(pair)
        ls.append((a, b))
    topo = Topology(tuple(rs), tuple(ls), name=name, source=source, meta=dict(meta or {}))
    if check_connected:
        comps = topo.components()
        if len(comps) > 1:
            raise TopologyError(_disconnected(source, comps))
    return topo


def _disconnected(source: str, comps: Sequence[Sequence[str]]) -> str:
    return (
        f"{source}: the team is disconnected ({len(comps)} components: "
        f"{_short(comps[0])} cannot reach {_short(comps[1])})"
    )


def _range_links(robots: Sequence[Robot], radius: Any, source: str) -> list[tuple[str, str]]:
    """The links of a radio range: every pair of robots whose distance is below ``radius``
    (agent/graphs.py geometric_links, the rule of the generators), in robot order."""
    if (
        isinstance(radius, bool)
        or not isinstance(radius, (int, float))
        or not math.isfinite(radius)
        or radius <= 0
    ):
        raise TopologyError(f"{source}: 'range' must be a finite number > 0, not {radius!r}")
    missing = [r.id for r in robots if r.pos is None]
    if missing:
        raise TopologyError(
            f"{source}: with 'range' every robot needs a 'pos'; robot {missing[0]!r} has none"
        )
    dims = {len(r.pos or ()) for r in robots}
    if len(dims) > 1:
        raise TopologyError(f"{source}: with 'range' every pos must have the same dimension")
    if not robots:
        return []
    adj = geometric_links(np.array([r.pos for r in robots], dtype=np.float64), float(radius))
    ids = [r.id for r in robots]
    rows, cols = np.nonzero(np.triu(adj, 1))
    return [(ids[i], ids[j]) for i, j in zip(rows.tolist(), cols.tolist(), strict=True)]
