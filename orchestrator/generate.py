"""Topology generators: ring, line, grid and the random geometric team (radio range)."""

from __future__ import annotations

import math

import numpy as np

from agent.graphs import geometric_links
from orchestrator.topology import Robot, Topology, TopologyError


def ring(n: int) -> Topology:
    """n robots on a circle, each linked to the next."""
    robots = [
        Robot(
            str(i),
            (round(math.cos(2 * math.pi * i / n), 4), round(math.sin(2 * math.pi * i / n), 4)),
        )
        for i in range(n)
    ]
    links = [(str(i), str((i + 1) % n)) for i in range(n)]
    return Topology.build(robots, links, name=f"ring{n}", meta={"generator": "ring", "robots": n})


def line(n: int) -> Topology:
    """n robots in a row, each linked to the next."""
    robots = [Robot(str(i), (float(i), 0.0)) for i in range(n)]
    links = [(str(i), str(i + 1)) for i in range(n - 1)]
    return Topology.build(robots, links, name=f"line{n}", meta={"generator": "line", "robots": n})


def grid(rows: int, cols: int) -> Topology:
    """rows x cols robots on a lattice, linked to their 4 neighbours; id = row * cols + col."""
    robots = [
        Robot(str(r * cols + c), (float(c), float(-r))) for r in range(rows) for c in range(cols)
    ]
    links = [
        (str(r * cols + c), str(r * cols + c + dc + dr * cols))
        for r in range(rows)
        for c in range(cols)
        for dr, dc in ((0, 1), (1, 0))
        if r + dr < rows and c + dc < cols
    ]
    meta = {"generator": "grid", "rows": rows, "cols": cols}
    return Topology.build(robots, links, name=f"grid{rows}x{cols}", meta=meta)


def random_geometric(
    n: int, radius: float, seed: int = 0, side: float = 1.0, max_tries: int = 1000
) -> Topology:
    """Robots uniform in a side x side square, a link where the distance is under ``radius``;
    disconnected draws are rejected (up to ``max_tries``). Positions are rounded to 4
    decimals and the links computed from the rounded positions, so the file re-derives."""
    if n < 2:
        raise TopologyError(f"<random>: a team needs at least 2 robots, not {n}")
    if radius <= 0 or side <= 0:
        raise TopologyError("<random>: range and side must be positive")
    rng = np.random.default_rng(seed)
    for tries in range(1, max_tries + 1):
        pos = np.round(rng.uniform(0.0, side, size=(n, 2)), 4)
        adj = geometric_links(pos, radius)  # the one link rule (agent/graphs.py)
        links = [(str(i), str(j)) for i in range(n) for j in range(i + 1, n) if adj[i, j]]
        robots = [Robot(str(i), (float(pos[i, 0]), float(pos[i, 1]))) for i in range(n)]
        meta = {
            "generator": "rgg",
            "robots": n,
            "range": radius,
            "side": side,
            "seed": seed,
            "draw": tries,
        }
        try:
            return Topology.build(robots, links, name=f"rgg{n}", source="<random>", meta=meta)
        except TopologyError:
            continue
    raise TopologyError(
        f"<random>: no connected team of {n} robots with range {radius} in {max_tries} draws; "
        "raise --range"
    )
