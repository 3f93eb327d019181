"""Readers of topology files: the documented JSON, networkx node-link JSON, plain edge lists.

`load_topology(path)` picks the reader by content (a JSON object with ``nodes`` is
node-link, one with ``robots`` is ours, anything else not starting with ``{`` is an edge
list) and returns a validated `Topology` or raises a one-line `TopologyError`.

Limits (raise them with the keyword arguments): the file must be a regular file (a FIFO or a
device would hang or never end) of at most ``MAX_FILE_BYTES``; JSON may nest at most
``MAX_DEPTH`` levels, hold no integer over 4,300 digits and no lone surrogate (agent/files.py);
a team has at most ``MAX_ROBOTS`` robots, counted before the team is built. A UTF-8
byte-order mark is skipped. ``path`` may be the name of a shipped team (``rgg10``).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from agent.files import MAX_DEPTH, parse_json, read_regular_file
from agent.radio import LossCurve
from orchestrator.topology import (
    FORMAT,
    FORMAT_VERSION,
    Robot,
    Topology,
    TopologyError,
    resolve_topology,
    robot_id,
)

MAX_FILE_BYTES = 64 << 20
MAX_ROBOTS = 1000
_OURS_KEYS = {"format", "version", "name", "robots", "links", "range", "loss", "meta"}
_ROBOT_KEYS = {"id", "pos", "endpoint"}
_NODE_LINK_KEYS = {"directed", "multigraph", "graph", "nodes", "links", "edges"}
_NODE_LINK_EDGE_KEYS = {"source", "target"}


def load_topology(
    path: str | Path,
    *,
    max_bytes: int = MAX_FILE_BYTES,
    max_depth: int = MAX_DEPTH,
    max_robots: int = MAX_ROBOTS,
) -> Topology:
    """Read and validate a topology file in any supported format (limits: module docstring).
    ``path`` may name a shipped team (``rgg10``: orchestrator/topology.py resolve_topology)."""
    path = resolve_topology(path)
    src = str(path)
    try:
        text = read_regular_file(path, max_bytes).decode("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise TopologyError(f"{src}: cannot read topology file ({why})") from None
    if text.lstrip().startswith(("{", "[")):
        try:
            data = parse_json(text, max_depth)
        except json.JSONDecodeError as exc:
            where = f" at line {exc.lineno} column {exc.colno}" if exc.pos else ""
            raise TopologyError(f"{src}: malformed JSON{where}: {exc.msg}") from None
        topo = topology_from_json(data, src, default_name=Path(path).stem, max_robots=max_robots)
    else:
        topo = parse_edge_list(text, src, name=Path(path).stem, max_robots=max_robots)
    return topo


def _check_count(count: int, source: str, max_robots: int) -> None:
    """The robot limit, checked before a team is built (links and components cost time)."""
    if count > max_robots:
        raise TopologyError(
            f"{source}: {count} robots is over the limit of {max_robots} (max_robots)"
        )


def topology_from_json(
    data: Any, source: str, default_name: str = "", max_robots: int = MAX_ROBOTS
) -> Topology:
    """A topology from parsed JSON: our format or networkx node-link."""
    if not isinstance(data, dict):
        raise TopologyError(f"{source}: expected a JSON object with 'robots' and 'links'")
    if "nodes" in data:
        return _from_node_link(data, source, default_name, max_robots)
    return _from_ours(data, source, default_name, max_robots)


def _from_ours(data: dict[str, Any], source: str, default_name: str, max_robots: int) -> Topology:
    unknown = sorted(set(data) - _OURS_KEYS)
    if unknown:
        raise TopologyError(
            f"{source}: unknown key(s) {unknown}; allowed: {sorted(_OURS_KEYS)} "
            "(networkx node-link files have 'nodes')"
        )
    if data.get("format", FORMAT) != FORMAT:
        raise TopologyError(f"{source}: format is {data['format']!r}, expected {FORMAT!r}")
    version = data.get("version", FORMAT_VERSION)
    if isinstance(version, bool) or version not in range(1, FORMAT_VERSION + 1):
        raise TopologyError(
            f"{source}: version {version!r} is not supported "
            f"(this reader knows 1..{FORMAT_VERSION})"
        )
    name = data.get("name", default_name)
    if not isinstance(name, str):
        raise TopologyError(f"{source}: 'name' must be a string")
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise TopologyError(f"{source}: 'meta' must be an object")
    if "robots" not in data:
        raise TopologyError(f"{source}: missing 'robots' (a list of robot ids or objects)")
    robots_raw = data["robots"]
    if not isinstance(robots_raw, list):
        raise TopologyError(f"{source}: 'robots' must be a list")
    _check_count(len(robots_raw), source, max_robots)
    robots = [_robot(entry, source) for entry in robots_raw]
    for key in ("range", "loss"):
        if key in data and version < 2:
            raise TopologyError(f"{source}: {key!r} needs version 2 (this file says {version})")
    if "range" in data:
        if "links" in data:
            raise TopologyError(
                f"{source}: give 'links' or 'range', not both (with 'range' the links are "
                "the pairs of robots closer than it)"
            )
        return Topology.from_range(
            robots, data["range"], _loss(data, source), name=name, source=source, meta=meta
        )
    if "loss" in data:
        raise TopologyError(f"{source}: 'loss' needs a 'range' (it is a function of distance)")
    links_raw = data.get("links")
    if not isinstance(links_raw, list):
        raise TopologyError(
            f"{source}: missing or bad 'links' (a list of [id, id] pairs), or give 'range'"
        )
    for k, link in enumerate(links_raw):
        if not isinstance(link, list) or len(link) != 2:
            raise TopologyError(f"{source}: link {k} is {link!r}, expected [id, id]")
    return Topology.build(robots, links_raw, name=name, source=source, meta=meta)


def _loss(data: dict[str, Any], source: str) -> LossCurve | None:
    """The ``loss`` curve of a range file (agent/radio.py), or None."""
    if "loss" not in data:
        return None
    try:
        return LossCurve.from_dict(data["loss"])
    except ValueError as exc:
        raise TopologyError(f"{source}: {exc}") from None


def _robot(entry: Any, source: str, what: str = "robot") -> Robot:
    if not isinstance(entry, dict):
        return Robot(robot_id(entry, source))
    unknown = sorted(set(entry) - _ROBOT_KEYS)
    if unknown:
        raise TopologyError(
            f"{source}: {what} {entry.get('id')!r} has unknown key(s) {unknown}; "
            f"allowed: {sorted(_ROBOT_KEYS)}"
        )
    if "id" not in entry:
        raise TopologyError(f"{source}: a {what} entry lacks 'id': {entry!r}")
    rid = robot_id(entry["id"], source)
    pos = entry.get("pos")
    if pos is not None:
        ok = (
            isinstance(pos, list)
            and len(pos) in (2, 3)
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in pos)
            and all(math.isfinite(x) for x in pos)
        )
        if not ok:
            raise TopologyError(f"{source}: robot {rid!r} has pos {pos!r}, expected [x, y]")
        pos = tuple(float(x) for x in pos)
    endpoint = entry.get("endpoint")
    if endpoint is not None and not isinstance(endpoint, str):
        raise TopologyError(f"{source}: robot {rid!r} has a non-string endpoint")
    return Robot(rid, pos, endpoint)


def _from_node_link(
    data: dict[str, Any], source: str, default_name: str, max_robots: int = MAX_ROBOTS
) -> Topology:
    unknown = sorted(set(data) - _NODE_LINK_KEYS)
    if unknown:
        raise TopologyError(f"{source}: node-link file has unknown key(s) {unknown}")
    if data.get("directed", False):
        raise TopologyError(f"{source}: node-link graph is directed; links must be undirected")
    if data.get("multigraph", False):
        raise TopologyError(f"{source}: node-link graph is a multigraph; duplicate links")
    graph = data.get("graph", {})
    name = graph.get("name", default_name) if isinstance(graph, dict) else default_name
    nodes = data["nodes"]
    edges = data.get("links", data.get("edges", []))
    if not isinstance(nodes, list) or not isinstance(edges, list):
        raise TopologyError(f"{source}: node-link 'nodes' and 'links' must be lists")
    _check_count(len(nodes), source, max_robots)
    robots = [_robot(n if isinstance(n, dict) else {"id": n}, source, "node") for n in nodes]
    links = []
    for k, e in enumerate(edges):
        if not isinstance(e, dict) or not {"source", "target"} <= set(e):
            raise TopologyError(f"{source}: link {k} is {e!r}, expected source and target")
        extra = sorted(set(e) - _NODE_LINK_EDGE_KEYS)
        if extra:
            raise TopologyError(
                f"{source}: link {k} has attribute(s) {extra}; links are unweighted"
            )
        links.append([e["source"], e["target"]])
    return Topology.build(
        robots, links, name=str(name), source=source, meta={"read_from": "node-link"}
    )


def parse_edge_list(
    text: str, source: str, name: str = "", max_robots: int = MAX_ROBOTS
) -> Topology:
    """Edge list: ``a b`` per line (spaces, tabs or a comma), ``#`` comments, a lone id
    declares a robot; a trailing ``{}`` (networkx write_edgelist without data) is allowed."""
    robots: list[str] = []
    known: set[str] = set()
    links: list[tuple[str, str]] = []

    def add(rid: str) -> None:
        if rid not in known:
            known.add(rid)
            robots.append(rid)

    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.split("#", 1)[0].replace(",", " ").strip()
        if not line:
            continue
        parts = line.split()
        if parts[-1] == "{}":
            parts = parts[:-1]
        if len(parts) not in (1, 2):
            raise TopologyError(
                f"{source}: line {lineno}: expected 'a b' or a lone robot id, got {raw.strip()!r}"
            )
        ids = [robot_id(p, source, f"line {lineno}: robot id") for p in parts]
        for rid in ids:
            add(rid)
        if len(ids) == 2:
            links.append((ids[0], ids[1]))
    _check_count(len(robots), source, max_robots)
    return Topology.build(robots, links, name=name, source=source, meta={"read_from": "edge list"})
