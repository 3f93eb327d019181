"""Robot formations drawn at random, numpy only: lattices, platoons, lines, rings, stars,
trees, clusters and unit-square random geometric teams (each family many graphs, not one per
size).

``draw(family, n, rng)`` returns a connected team of exactly ``n`` robots as (adjacency
[n, n] bool, positions [n, 2]).
The families and how each is drawn:

==========  ==============================================================================
lattice     an r x c grid (aspect 1..3) with 0-15 % of its robots missing and 0-3 extra
            diagonal links (missing robots that would disconnect it are kept)
platoon     a 2 x k ladder, 0-2 rungs missing (k = n / 2; an odd team lacks one end robot)
line        a path with 0-2 chords of 2-4 hops
ring        a cycle with 0-2 chords
star        a hub and its leaves; half of the time a second level (leaves of leaves)
tree        a uniform random labelled tree (a random Pruefer sequence)
clusters    2-4 random geometric clusters (each connected; radius 1.2-1.8 times the
            threshold, at least 0.3) joined in a chain by 1-2 links
rgg-square  uniform in the unit square at one fixed radius, between the connectivity
            threshold sqrt(ln n / (pi n)) and 1.8 times it (connected draws only)
==========  ==============================================================================

Positions are where the robots stand (a lattice's grid points, a ring's circle, ...), for
topology files and pictures; the links are the family's, not a radius rule (except rgg-square
and clusters).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agent.graphs import geometric_links

FAMILIES = ("lattice", "platoon", "line", "ring", "star", "tree", "clusters", "rgg-square")
Drawn = tuple[np.ndarray, np.ndarray]


def connected(adj: np.ndarray) -> bool:
    """Whether the graph of a boolean adjacency matrix is connected (and not empty)."""
    n = len(adj)
    if n == 0:
        return False
    seen = np.zeros(n, dtype=bool)
    seen[0] = True
    frontier = seen.copy()
    while frontier.any():
        nxt = adj[frontier].any(axis=0) & ~seen
        seen |= nxt
        frontier = nxt
    return bool(seen.all())


def _link(adj: np.ndarray, i: int, j: int) -> None:
    if i != j:
        adj[i, j] = adj[j, i] = True


def _grid(rows: int, cols: int) -> Drawn:
    n = rows * cols
    adj = np.zeros((n, n), dtype=bool)
    for r in range(rows):
        for c in range(cols):
            k = r * cols + c
            if c + 1 < cols:
                _link(adj, k, k + 1)
            if r + 1 < rows:
                _link(adj, k, k + cols)
    pos = np.array([(c, r) for r in range(rows) for c in range(cols)], dtype=np.float64)
    return adj, pos


def _remove(adj: np.ndarray, pos: np.ndarray, count: int, rng: np.random.Generator) -> Drawn:
    """Take ``count`` random robots out, each only if the rest stays connected (a connected
    graph always has a robot whose loss keeps it so: a leaf of a spanning tree)."""
    keep = np.ones(len(adj), dtype=bool)
    while count > 0:
        for k in rng.permutation(np.nonzero(keep)[0]):
            trial = keep.copy()
            trial[k] = False
            if connected(adj[np.ix_(trial, trial)]):
                keep, count = trial, count - 1
                break
    return adj[np.ix_(keep, keep)], pos[keep]


def lattice(n: int, rng: np.random.Generator) -> Drawn:
    miss = rng.uniform(0.0, 0.15)
    aspect = rng.uniform(1.0, 3.0)
    total = max(n, round(n / (1.0 - miss)))
    rows = max(2, round(np.sqrt(total / aspect)))
    cols = max(2, -(-total // rows))  # rows * cols >= n
    adj, pos = _grid(rows, cols)
    adj, pos = _remove(adj, pos, rows * cols - n, rng)
    for _ in range(int(rng.integers(0, 4))):  # a few diagonal links
        i = int(rng.integers(len(pos)))
        d = np.abs(pos - pos[i])
        near = np.nonzero((d[:, 0] == 1.0) & (d[:, 1] == 1.0))[0]
        if len(near):
            _link(adj, i, int(rng.choice(near)))
    return adj, pos


def platoon(n: int, rng: np.random.Generator) -> Drawn:
    k = max(2, -(-n // 2))
    adj, pos = _grid(2, k)
    rungs = [c for c in range(1, k - 1)]
    for c in rng.permutation(rungs)[: int(rng.integers(0, 3))] if rungs else []:
        adj[c, c + k] = adj[c + k, c] = False  # still connected: both rails stay whole
    if 2 * k > n:  # an odd team: the last robot of the second rail is not there
        keep = np.arange(2 * k) != 2 * k - 1
        adj, pos = adj[np.ix_(keep, keep)], pos[keep]
    return adj, pos


def _chords(adj: np.ndarray, rng: np.random.Generator, ring: bool) -> None:
    n = len(adj)
    for _ in range(int(rng.integers(0, 3))):
        i, hop = int(rng.integers(n)), int(rng.integers(2, 5))
        j = (i + hop) % n if ring else i + hop
        if j < n and n > 3:
            _link(adj, i, j)


def line(n: int, rng: np.random.Generator) -> Drawn:
    adj = np.zeros((n, n), dtype=bool)
    for i in range(n - 1):
        _link(adj, i, i + 1)
    _chords(adj, rng, ring=False)
    return adj, np.stack([np.arange(n, dtype=np.float64), np.zeros(n)], axis=1)


def ring(n: int, rng: np.random.Generator) -> Drawn:
    adj = np.zeros((n, n), dtype=bool)
    for i in range(n):
        _link(adj, i, (i + 1) % n)
    _chords(adj, rng, ring=True)
    a = 2 * np.pi * np.arange(n) / n
    return adj, np.stack([np.cos(a), np.sin(a)], axis=1)


def star(n: int, rng: np.random.Generator) -> Drawn:
    adj = np.zeros((n, n), dtype=bool)
    two_level = n >= 7 and rng.random() < 0.5
    first = int(rng.integers(2, max(3, n // 3))) if two_level else n - 1
    for i in range(1, first + 1):
        _link(adj, 0, i)
    for i in range(first + 1, n):
        _link(adj, i, int(rng.integers(1, first + 1)))
    pos = rng.uniform(-1, 1, size=(n, 2))
    pos[0] = 0.0
    return adj, pos


def tree(n: int, rng: np.random.Generator) -> Drawn:
    adj = np.zeros((n, n), dtype=bool)
    if n == 2:
        _link(adj, 0, 1)
    elif n > 2:  # decode a random Pruefer sequence
        seq = list(rng.integers(0, n, size=n - 2))
        degree = np.ones(n, dtype=int)
        for s in seq:
            degree[s] += 1
        for s in seq:
            leaf = int(np.nonzero(degree == 1)[0][0])
            _link(adj, leaf, int(s))
            degree[leaf] -= 1
            degree[s] -= 1
        u, v = np.nonzero(degree == 1)[0]
        _link(adj, int(u), int(v))
    return adj, rng.uniform(0, 1, size=(n, 2))


def threshold_radius(n: int) -> float:
    """The unit square's connectivity threshold sqrt(ln n / (pi n))."""
    return float(np.sqrt(np.log(max(n, 2)) / (np.pi * max(n, 2))))


def _rgg(n: int, radius: float, rng: np.random.Generator, tries: int = 10_000) -> Drawn:
    for _ in range(tries):
        pos = rng.uniform(0, 1, size=(n, 2))
        adj = geometric_links(pos, radius)
        if connected(adj):
            return adj, pos
    raise RuntimeError(f"no connected rgg of {n} robots at radius {radius:.3f}")


def rgg_square(n: int, rng: np.random.Generator) -> Drawn:
    r = threshold_radius(n) * rng.uniform(1.0, 1.8)
    # near the threshold most draws are disconnected: widen slowly until one is not
    for _ in range(50):
        try:
            return _rgg(n, r, rng, tries=200)
        except RuntimeError:
            r *= 1.05
    return _rgg(n, r, rng)


def clusters(n: int, rng: np.random.Generator) -> Drawn:
    k = int(rng.integers(2, 5)) if n >= 8 else 2
    sizes = np.full(k, n // k)
    sizes[: n % k] += 1
    adj = np.zeros((n, n), dtype=bool)
    pos = np.zeros((n, 2))
    start = 0
    starts = []
    for c, m in enumerate(sizes):
        m = int(m)
        r = max(threshold_radius(m) * rng.uniform(1.2, 1.8), 0.3) if m > 2 else 1.5
        sub, p = _rgg(m, r, rng)
        adj[start : start + m, start : start + m] = sub
        pos[start : start + m] = p + np.array([1.5 * c, 0.0])
        starts.append((start, m))
        start += m
    for (a, ma), (b, mb) in zip(starts, starts[1:], strict=False):
        for _ in range(int(rng.integers(1, 3))):
            _link(adj, a + int(rng.integers(ma)), b + int(rng.integers(mb)))
    return adj, pos


_DRAW: dict[str, Callable[[int, np.random.Generator], Drawn]] = {
    "lattice": lattice,
    "platoon": platoon,
    "line": line,
    "ring": ring,
    "star": star,
    "tree": tree,
    "clusters": clusters,
    "rgg-square": rgg_square,
}


def draw(family: str, n: int, rng: np.random.Generator) -> Drawn:
    """One connected team of ``family`` with ``n`` robots (module docstring)."""
    if family not in _DRAW:
        raise ValueError(f"family must be one of {FAMILIES}, not {family!r}")
    if n < 3:
        raise ValueError(f"a formation needs at least 3 robots, not {n}")
    adj, pos = _DRAW[family](n, rng)
    assert connected(adj) and len(adj) == n, family
    return adj, pos
