"""Readers of topology files: the documented JSON, networkx node-link JSON, plain edge lists.

`load_topology(path)` picks the reader by content (a JSON object with ``nodes`` is
node-link, one with ``robots`` is ours, anything else not starting with ``{`` is an edge
list) and returns a validated `Topology` or raises a one-line `TopologyError`.

Limits, checked before parsing (raise them with the keyword arguments): the file must be a
regular file (a FIFO or a device would hang or never end) of at most ``MAX_FILE_BYTES``;
JSON may nest at most ``MAX_DEPTH`` levels (deeper input would exhaust Python's stack); a
team has at most ``MAX_ROBOTS`` robots. A UTF-8 byte-order mark is skipped.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

from orchestrator.topology import FORMAT, FORMAT_VERSION, Robot, Topology, TopologyError, robot_id

MAX_FILE_BYTES = 64 << 20
MAX_DEPTH = 64
MAX_ROBOTS = 1000
_OURS_KEYS = {"format", "version", "name", "robots", "links", "meta"}
_ROBOT_KEYS = {"id", "pos", "endpoint"}
_NODE_LINK_KEYS = {"directed", "multigraph", "graph", "nodes", "links", "edges"}
_NODE_LINK_EDGE_KEYS = {"source", "target"}


def _depth(text: str) -> int:
    """The deepest nesting of brackets outside strings (a cheap pre-check, no recursion)."""
    depth = deepest = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def load_topology(
    path: str | Path,
    *,
    max_bytes: int = MAX_FILE_BYTES,
    max_depth: int = MAX_DEPTH,
    max_robots: int = MAX_ROBOTS,
) -> Topology:
    """Read and validate a topology file in any supported format (limits: module docstring)."""
    import stat

    src = str(path)
    try:
        st = Path(path).stat()
        if not stat.S_ISREG(st.st_mode):
            raise TopologyError(f"{src}: not a regular file (a FIFO, device or directory)")
        if st.st_size > max_bytes:
            raise TopologyError(
                f"{src}: {st.st_size} bytes is over the {max_bytes}-byte limit (max_bytes)"
            )
        text = Path(path).read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise TopologyError(f"{src}: cannot read topology file ({why})") from None
    if text.lstrip().startswith(("{", "[")):
        if _depth(text) > max_depth:
            raise TopologyError(f"{src}: JSON nested deeper than {max_depth} levels")
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise TopologyError(
                f"{src}: malformed JSON at line {exc.lineno} column {exc.colno}: {exc.msg}"
            ) from None
        topo = topology_from_json(data, src, default_name=Path(path).stem)
    else:
        topo = parse_edge_list(text, src, name=Path(path).stem)
    if len(topo) > max_robots:
        raise TopologyError(
            f"{src}: {len(topo)} robots is over the limit of {max_robots} (max_robots)"
        )
    return topo


def topology_from_json(data: Any, source: str, default_name: str = "") -> Topology:
    """A topology from parsed JSON: our format or networkx node-link."""
    if not isinstance(data, dict):
        raise TopologyError(f"{source}: expected a JSON object with 'robots' and 'links'")
    if "nodes" in data:
        return _from_node_link(data, source, default_name)
    return _from_ours(data, source, default_name)


def _from_ours(data: dict[str, Any], source: str, default_name: str) -> Topology:
    unknown = sorted(set(data) - _OURS_KEYS)
    if unknown:
        raise TopologyError(
            f"{source}: unknown key(s) {unknown}; allowed: {sorted(_OURS_KEYS)} "
            "(networkx node-link files have 'nodes')"
        )
    if data.get("format", FORMAT) != FORMAT:
        raise TopologyError(f"{source}: format is {data['format']!r}, expected {FORMAT!r}")
    version = data.get("version", FORMAT_VERSION)
    if version != FORMAT_VERSION:
        raise TopologyError(f"{source}: version {version!r} is not supported (expected 1)")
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
    links_raw = data.get("links")
    if not isinstance(links_raw, list):
        raise TopologyError(f"{source}: missing or bad 'links' (a list of [id, id] pairs)")
    robots = [_robot(entry, source) for entry in robots_raw]
    for k, link in enumerate(links_raw):
        if not isinstance(link, list) or len(link) != 2:
            raise TopologyError(f"{source}: link {k} is {link!r}, expected [id, id]")
    return Topology.build(robots, links_raw, name=name, source=source, meta=meta)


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


def _from_node_link(data: dict[str, Any], source: str, default_name: str) -> Topology:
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


def parse_edge_list(text: str, source: str, name: str = "") -> Topology:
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
    return Topology.build(robots, links, name=name, source=source, meta={"read_from": "edge list"})
