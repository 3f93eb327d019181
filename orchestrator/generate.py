"""Topology generators, each with positions: ring, line, grid, star, platoon, a random tree
and the random geometric team (radio range); `make(shape, size)` is ``orchestrator make``.

The random geometric team is written with its positions and ``range`` (its links computed on
load); `with_range` turns any shape into such a team (``make SHAPE SIZE --range R``)."""

from __future__ import annotations

import math
import warnings

import numpy as np

from agent import formations
from agent.graphs import geometric_links
from orchestrator.topology import Robot, Topology, TopologyError, TopologyWarning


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
        if not formations.connected(geometric_links(pos, radius)):  # the one link rule
            continue
        robots = [Robot(str(i), (float(pos[i, 0]), float(pos[i, 1]))) for i in range(n)]
        meta = {
            "generator": "rgg",
            "robots": n,
            "range": radius,
            "side": side,
            "seed": seed,
            "draw": tries,
        }
        return Topology.from_range(robots, radius, name=f"rgg{n}", source="<random>", meta=meta)
    raise TopologyError(
        f"<random>: no connected team of {n} robots with range {radius} in {max_tries} draws; "
        "raise --range"
    )


def star(n: int) -> Topology:
    """A hub (robot 0) at the centre and n - 1 leaves on the unit circle around it."""
    if n < 2:
        raise TopologyError(f"<star>: a team needs at least 2 robots, not {n}")
    robots = [Robot("0", (0.0, 0.0))] + [
        Robot(
            str(i),
            (
                round(math.cos(2 * math.pi * (i - 1) / (n - 1)), 4),
                round(math.sin(2 * math.pi * (i - 1) / (n - 1)), 4),
            ),
        )
        for i in range(1, n)
    ]
    links = [("0", str(i)) for i in range(1, n)]
    return Topology.build(robots, links, name=f"star{n}", meta={"generator": "star", "robots": n})


def platoon(k: int) -> Topology:
    """A 2 x k ladder: two rails of k robots side by side, each robot linked to the next on
    its rail and to the one beside it (ids 0..k-1 the first rail, k..2k-1 the second)."""
    if k < 1:
        raise TopologyError(f"<platoon>: a platoon needs k >= 1, not {k}")
    robots = [Robot(str(r * k + c), (float(c), float(-r))) for r in range(2) for c in range(k)]
    links = [(str(c), str(c + 1)) for c in range(k - 1)]
    links += [(str(k + c), str(k + c + 1)) for c in range(k - 1)]
    links += [(str(c), str(k + c)) for c in range(k)]
    meta = {"generator": "platoon", "rows": 2, "cols": k}
    return Topology.build(robots, links, name=f"platoon2x{k}", meta=meta)


def tree(n: int, seed: int = 0) -> Topology:
    """A uniform random labelled tree of n robots (a random Pruefer sequence, agent/
    formations.py), at random positions in the unit square (rounded to 4 decimals)."""
    if n < 2:
        raise TopologyError(f"<tree>: a team needs at least 2 robots, not {n}")
    adj, pos = formations.tree(n, np.random.default_rng(seed))
    robots = [
        Robot(str(i), (round(float(x), 4), round(float(y), 4))) for i, (x, y) in enumerate(pos)
    ]
    links = [(str(i), str(j)) for i in range(n) for j in range(i + 1, n) if adj[i, j]]
    meta = {"generator": "tree", "robots": n, "seed": seed}
    return Topology.build(robots, links, name=f"tree{n}", meta=meta)


def with_range(topo: Topology, radius: float) -> Topology:
    """``topo``'s robots at their positions with a radio range in place of its links: the
    links are the pairs closer than ``radius`` (written as ``range``). A range that leaves
    the team disconnected is a one-line `TopologyError`."""
    if not math.isfinite(radius) or radius <= 0:
        raise TopologyError(f"<{topo.name}>: --range must be a finite number > 0, not {radius}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TopologyWarning)
        out = Topology.from_range(
            topo.robots, radius, name=topo.name, source=f"<{topo.name}>", meta=topo.meta
        )
    comps = out.components()
    if len(comps) > 1:
        raise TopologyError(
            f"<{topo.name}>: range {radius:g} leaves the team disconnected ({len(comps)} "
            "components); raise --range"
        )
    return out


#: ``orchestrator make SHAPE SIZE``: the shapes and the size each takes
SHAPES = {
    "grid": "RxC",
    "line": "N",
    "ring": "N",
    "star": "N",
    "platoon": "2xK (or K)",
    "tree": "N",
    "random": "N",
}
#: the range of ``make random`` (and ``orchestrator random``) when none is given
RANDOM_RANGE = 0.45
#: the largest team `make` writes (the topology reader's limit, orchestrator/formats.py)
MAX_MAKE_ROBOTS = 1000


def _size(shape: str, size: str) -> tuple[int, ...]:
    """The numbers of a SIZE argument, or a one-line `TopologyError`."""
    want = SHAPES[shape]
    parts = size.lower().split("x")
    if not all(p.isdigit() and len(p) <= 18 for p in parts) or len(parts) > 2:
        raise TopologyError(f"make {shape}: size {size!r} is not {want}")
    nums = tuple(int(p) for p in parts)
    if shape == "grid" and len(nums) != 2:
        raise TopologyError(f"make grid: size {size!r} is not RxC (such as 3x4)")
    if shape == "platoon":
        if len(nums) == 2 and nums[0] != 2:
            raise TopologyError(f"make platoon: size {size!r} is not 2xK (a platoon has 2 rails)")
        nums = nums[-1:]
    elif shape != "grid" and len(nums) != 1:
        raise TopologyError(f"make {shape}: size {size!r} is not N (a number of robots)")
    robots = (
        nums[0] * nums[1] if shape == "grid" else 2 * nums[0] if shape == "platoon" else nums[0]
    )
    least = 3 if shape == "ring" else 2
    if robots < least:
        raise TopologyError(
            f"make {shape}: a {shape} needs at least {least} robots, {size} makes {robots}"
        )
    if robots > MAX_MAKE_ROBOTS:
        raise TopologyError(f"make {shape}: {robots} robots is over the limit of {MAX_MAKE_ROBOTS}")
    return nums


def make(
    shape: str, size: str, seed: int = 0, radius: float | None = None, side: float = 1.0
) -> Topology:
    """The team ``orchestrator make SHAPE SIZE`` writes (``SHAPES``); ``seed`` for tree and
    random, ``side`` for random; ``radius`` the range of random (default 0.45) and, given for
    another shape, its links from its positions (`with_range`). Raises a one-line
    `TopologyError`."""
    if shape not in SHAPES:
        raise TopologyError(f"make: unknown shape {shape!r}; one of {', '.join(SHAPES)}")
    nums = _size(shape, size)
    if shape == "random":
        radius = RANDOM_RANGE if radius is None else radius
        if not (math.isfinite(radius) and math.isfinite(side)):
            raise TopologyError("<random>: range and side must be finite")
        return random_geometric(nums[0], radius, seed=seed, side=side)
    if shape == "grid":
        topo = grid(nums[0], nums[1])
    elif shape == "platoon":
        topo = platoon(nums[0])
    elif shape == "tree":
        topo = tree(nums[0], seed)
    else:
        topo = {"line": line, "ring": ring, "star": star}[shape](nums[0])
    return topo if radius is None else with_range(topo, radius)
