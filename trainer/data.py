"""Random connected team topologies with exact lambda_2 labels, batched and cached.

    python -m trainer data --count 100000 --family rgg     # build (or reuse) a cached set
    python -m trainer data --family mix --sizes 4 100 --degree 0 14 --aspect 4 --count 20000

Families:
  rgg  random geometric graph: robots uniform in a rectangle of area 1 (the unit square
       when ``aspect`` is 1), a link where the distance is below the radio range. The default.
  er   Erdos-Renyi G(n, p).
  ws   Watts-Strogatz small world: a ring where each robot links its k nearest, each link
       rewired to a random robot with probability beta (beta 0: a k-regular ring lattice).
  mix  each graph's family drawn from MIX (rgg half the time, er and ws a quarter each).
  mixf each graph's family drawn from MIXF: the mix half the time (rgg, er, ws as 2:1:1),
       robot formations the other half (agent/formations.py: lattice, platoon, line, ring,
       star, rgg-square, a twelfth each); the formations ``tree`` and ``clusters``
       (HELD_OUT) are in no training set, to measure what the models do on families they
       never saw.
  lattice, platoon, line, ring, star, tree, clusters, rgg-square: one formation family
       (agent/formations.py; density and arena options do not apply).

Density. With ``degree`` empty, rgg uses the fixed ``radius`` in the unit square and er
the fixed ``p`` (the paper's setting). With ``degree = (LO, HI)`` every graph draws a target
mean degree uniform in [lo(n), hi(n)], lo(n) = LO, or 1.2 ln n + 1 when LO is 0 (below it a
random geometric team is rarely connected), hi(n) = min(HI, n - 1); rgg sets its range from
it (the chance that two uniform points of the rectangle are within r, solved for r), er its
p = d / (n - 1), ws its k = d rounded to an even number >= 2 and beta uniform in
[0, ``rewire``]. ``aspect`` A > 1 draws each rgg arena's width/height log-uniform in [1, A].
``size_weight`` "inverse" draws size n with probability proportional to 1/n (as many robots
of every size) instead of uniformly (as many graphs).

Disconnected draws are rejected. Labels are the second-smallest eigenvalue of the
Laplacian L = D - A in float64, from one batched ``numpy.linalg.eigvalsh`` per chunk.
A set is stored grouped by graph size so that batches need no padding.
"""

from __future__ import annotations

import hashlib
import json
import sys
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

# the graph math lives in agent/graphs.py; re-exported here for the trainer's callers
from agent import formations
from agent.graphs import (  # noqa: F401
    CONNECTED_TOL,
    algebraic_connectivity,
    geometric_links,
    laplacian,
)
from trainer.cli import arg

FAMILIES = ("rgg", "er", "ws", "mix", "mixf", *formations.FAMILIES)
MIX = {"rgg": 0.5, "er": 0.25, "ws": 0.25}
#: the formation families held out of every training set (evaluated apart: docs/trust.md)
HELD_OUT = ("tree", "clusters")
#: ``mixf``: the mix and the formations (agent/formations.py) but the held-out ones, half each
MIXF = {
    "rgg": 0.25,
    "er": 0.125,
    "ws": 0.125,
    **{f: 0.5 / 6 for f in formations.FAMILIES if f not in HELD_OUT},
}
FAMILY_CODE = {"rgg": 0, "er": 1, "ws": 2, **{f: 3 + k for k, f in enumerate(formations.FAMILIES)}}
MIXES = {"mix": MIX, "mixf": MIXF}
#: how sizes are drawn: uniformly (as many graphs of each size), or "inverse" (P(n) ~ 1/n:
#: as many robots of each size, so small teams are not swamped by big ones in the loss)
SIZE_WEIGHTS = ("uniform", "inverse")
_CHUNK_ENTRIES = 8_000_000  # adjacency entries per eigvalsh chunk (64 MB of float64)


@dataclass(frozen=True)
class GraphSpec:
    """How a set of graphs is drawn; every field is recorded in datasets and weights."""

    family: str = arg("rgg", "rgg, er, ws or mix")
    sizes: tuple[int, ...] = arg((9, 10, 11), "robots per graph, drawn uniformly")
    count: int = arg(100_000, "graphs")
    seed: int = arg(0, "random seed")
    radius: float = arg(0.45, "rgg: radio range in the unit square (when degree is empty)")
    p: float = arg(0.3, "er: link probability (when degree is empty)")
    degree: tuple[float, ...] = arg((), "mean degree LO HI per graph (LO 0: 1.2 ln n + 1)")
    aspect: float = arg(1.0, "rgg: largest arena width/height (area 1)")
    rewire: float = arg(0.3, "ws: largest rewiring probability")
    size_weight: str = arg("uniform", 'sizes drawn uniformly, or "inverse": P(n) ~ 1/n')

    def __post_init__(self) -> None:
        # one spelling per value, so the cache key does not depend on 14 vs 14.0
        object.__setattr__(self, "sizes", tuple(int(n) for n in self.sizes))
        object.__setattr__(self, "degree", tuple(float(d) for d in self.degree))
        for name in ("radius", "p", "aspect", "rewire"):
            object.__setattr__(self, name, float(getattr(self, name)))
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {FAMILIES}, not {self.family!r}")
        if not self.sizes or min(self.sizes) < 2:
            raise ValueError(f"sizes must be >= 2, got {self.sizes}")
        if self.count < 1:
            raise ValueError("count must be >= 1")
        if self.degree and (len(self.degree) != 2 or not 0 <= self.degree[0] <= self.degree[1]):
            raise ValueError(f"degree takes LO HI with 0 <= LO <= HI, got {list(self.degree)}")
        if self.family in ("ws", "mix", "mixf") and not self.degree:
            raise ValueError(f"family {self.family} needs a degree range (--degree LO HI)")
        if self.size_weight not in SIZE_WEIGHTS:
            raise ValueError(f"size_weight must be one of {SIZE_WEIGHTS}")
        if not self.aspect >= 1.0 or not 0.0 <= self.rewire <= 1.0:
            raise ValueError("aspect must be >= 1 and rewire within [0, 1]")

    @classmethod
    def from_record(cls, record: Mapping[str, Any], **changes: Any) -> GraphSpec:
        """The spec a weights file's provenance recorded (``train_data``, ``val_data``: lists
        where the spec has tuples), with ``changes`` applied."""
        d = {**record, **changes}
        for key in ("sizes", "degree"):
            d[key] = tuple(d.get(key, ()))
        return cls(**d)

    def key(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass
class GraphSet:
    """Graphs grouped by size: ``adj[n]`` uint8 [B, n, n], ``lam2[n]`` float64 [B],
    ``fam[n]`` uint8 [B] (FAMILY_CODE), ``pos[n]`` float32 [B, n, 2] (rgg; zeros otherwise)."""

    spec: GraphSpec
    adj: dict[int, np.ndarray] = field(default_factory=dict)
    lam2: dict[int, np.ndarray] = field(default_factory=dict)
    pos: dict[int, np.ndarray] = field(default_factory=dict)
    fam: dict[int, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return sum(len(v) for v in self.lam2.values())

    def all_labels(self) -> np.ndarray:
        return np.concatenate([self.lam2[n] for n in sorted(self.lam2)])

    def envelope(self) -> dict[str, object]:
        """What the set covers, as a weights file records it (agent/weights.py ENVELOPE_KEYS):
        sizes, mean degrees and robot degrees [lo, hi], and the families present."""
        deg = [self.adj[n].sum(axis=2) for n in sorted(self.adj)]
        mean_deg = np.concatenate([d.mean(axis=1) for d in deg])
        codes = sorted({int(c) for n in self.fam for c in np.unique(self.fam[n])})
        if not codes:  # a set cached before families were recorded
            codes = [FAMILY_CODE[self.spec.family]] if self.spec.family in FAMILY_CODE else []
        names = {v: k for k, v in FAMILY_CODE.items()}
        return {
            "sizes": [min(self.adj), max(self.adj)],
            "mean_degree": [round(float(mean_deg.min()), 4), round(float(mean_deg.max()), 4)],
            "degree": [int(min(d.min() for d in deg)), int(max(d.max() for d in deg))],
            "families": [names[c] for c in codes],
        }


def degree_bounds(n: int, degree: tuple[float, ...]) -> tuple[float, float]:
    """[lo(n), hi(n)] of the target mean degree for n robots (module docstring)."""
    lo = degree[0] if degree[0] > 0 else 1.2 * np.log(n) + 1.0
    hi = min(degree[1], n - 1.0)
    return min(lo, hi), hi


def _near_prob(r: np.ndarray, w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """P(|X - Y| < r) for X, Y uniform in a w x h rectangle (exact for r <= min(w, h))."""
    p = (np.pi * r**2 * w * h - 4.0 / 3.0 * r**3 * (w + h) + 0.5 * r**4) / (w * h) ** 2
    return np.clip(p, 1e-12, 1.0)


def rgg_radius(d: np.ndarray, n: int, w: np.ndarray, h: np.ndarray) -> np.ndarray:
    """The range that gives mean degree ``d`` in expectation (bisection on _near_prob)."""
    target = np.clip(d / (n - 1), 0.0, 1.0)
    lo, hi = np.zeros_like(d), np.hypot(w, h)
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        small = _near_prob(np.minimum(mid, np.minimum(w, h)), w, h) < target
        # past min(w, h) the closed form no longer holds: extrapolate linearly in r
        over = mid > np.minimum(w, h)
        if over.any():
            m = np.minimum(w, h)
            pm = _near_prob(m, w, h)
            small = np.where(over, pm + (1 - pm) * (mid - m) / (np.hypot(w, h) - m) < target, small)
        lo, hi = np.where(small, mid, lo), np.where(small, hi, mid)
    return 0.5 * (lo + hi)


def _draw_rgg(spec: GraphSpec, n: int, k: int, rng: np.random.Generator):
    if spec.degree:
        lo, hi = degree_bounds(n, spec.degree)
        d = rng.uniform(lo, hi, k)
        ratio = np.exp(rng.uniform(0.0, np.log(spec.aspect), k))
        w, h = np.sqrt(ratio), 1.0 / np.sqrt(ratio)
        r = rgg_radius(d, n, w, h)
    else:
        w = h = np.ones(k)
        r = np.full(k, spec.radius)
    pos = rng.random((k, n, 2)) * np.stack([w, h], -1)[:, None, :]
    return geometric_links(pos, r), pos


def _draw_er(spec: GraphSpec, n: int, k: int, rng: np.random.Generator):
    if spec.degree:
        lo, hi = degree_bounds(n, spec.degree)
        p = rng.uniform(lo, hi, k) / (n - 1)
    else:
        p = np.full(k, spec.p)
    upper = np.triu(rng.random((k, n, n)) < p[:, None, None], 1)
    return upper | upper.transpose(0, 2, 1), np.zeros((k, n, 2))


def _draw_ws(spec: GraphSpec, n: int, k: int, rng: np.random.Generator):
    lo, hi = degree_bounds(n, spec.degree)
    d = rng.uniform(lo, hi, k)
    beta = rng.uniform(0.0, spec.rewire, k)
    adj = np.zeros((k, n, n), dtype=bool)
    for g in range(k):
        half = int(np.clip(np.round(d[g] / 2), 1, max(1, (n - 1) // 2)))
        a = adj[g]
        ring = np.arange(n)
        for j in range(1, half + 1):
            a[ring, (ring + j) % n] = a[(ring + j) % n, ring] = True
        for j in range(1, half + 1):
            for i in range(n):
                t = (i + j) % n
                if a[i, t] and rng.random() < beta[g]:
                    free = np.flatnonzero(~a[i])
                    free = free[free != i]
                    if len(free):
                        u = int(free[rng.integers(len(free))])
                        a[i, t] = a[t, i] = False
                        a[i, u] = a[u, i] = True
    return adj, np.zeros((k, n, 2))


def _formation(family: str):  # noqa: ANN202 - a draw function like the others
    def draw(spec: GraphSpec, n: int, k: int, rng: np.random.Generator):  # noqa: ANN202
        drawn = [formations.draw(family, n, rng) for _ in range(k)]
        return np.stack([a for a, _ in drawn]), np.stack([p for _, p in drawn])

    return draw


_DRAW = {
    "rgg": _draw_rgg,
    "er": _draw_er,
    "ws": _draw_ws,
    **{f: _formation(f) for f in formations.FAMILIES},
}


def _draw(spec: GraphSpec, family: str, n: int, k: int, rng: np.random.Generator):
    adj, pos = _DRAW[family](spec, n, k, rng)
    adj[:, np.arange(n), np.arange(n)] = False
    return adj.astype(np.uint8), pos.astype(np.float32)


def _draw_connected(
    spec: GraphSpec, family: str, n: int, need: int, rng: np.random.Generator, chunk: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    adjs, lams, poss = [], [], []
    have = 0
    cap = max(16, min(chunk, _CHUNK_ENTRIES // (n * n)))
    while have < need:
        adj, pos = _draw(spec, family, n, min(cap, 2 * (need - have) + 64), rng)
        lam = algebraic_connectivity(adj)
        ok = lam > CONNECTED_TOL
        adjs.append(adj[ok])
        lams.append(lam[ok])
        poss.append(pos[ok])
        have += int(ok.sum())
    return np.concatenate(adjs)[:need], np.concatenate(lams)[:need], np.concatenate(poss)[:need]


def generate(spec: GraphSpec, chunk: int = 20_000) -> GraphSet:
    """Draw ``spec.count`` connected graphs, sizes uniform over ``spec.sizes``."""
    rng = np.random.default_rng(spec.seed)
    choices = np.asarray(spec.sizes)
    if spec.size_weight == "inverse":
        sizes = rng.choice(choices, size=spec.count, p=(1.0 / choices) / (1.0 / choices).sum())
    else:
        sizes = rng.choice(choices, size=spec.count)
    out = GraphSet(spec)
    mix = MIXES.get(spec.family)
    if mix is not None:
        names = list(mix)
        fams = rng.choice(len(names), size=spec.count, p=[mix[f] for f in names])
    for n in sorted(set(int(s) for s in sizes)):
        need = int((sizes == n).sum())
        if mix is None:
            adj, lam, pos = _draw_connected(spec, spec.family, n, need, rng, chunk)
            code = np.full(need, FAMILY_CODE[spec.family], dtype=np.uint8)
        else:
            parts = []
            for i, name in enumerate(names):
                k = int(((sizes == n) & (fams == i)).sum())
                if k:
                    a, y, q = _draw_connected(spec, name, n, k, rng, chunk)
                    parts.append((a, y, q, np.full(k, FAMILY_CODE[name], dtype=np.uint8)))
            adj, lam, pos, code = (np.concatenate(x) for x in zip(*parts, strict=True))
        out.adj[n], out.lam2[n], out.pos[n], out.fam[n] = adj, lam, pos, code
    return out


#: the one place datasets are cached: data/cache/ in the checkout, whatever folder a command
#: runs from (``--cache-dir DIR`` names another); nothing else in the trainer writes a cache
CACHE_DIR = Path(__file__).resolve().parents[1] / "data" / "cache"
CACHE_HELP = "dataset cache ('': data/cache/ in the checkout)"


def cache_dir(given: str | Path = "") -> Path:
    """The dataset cache folder: ``given`` (a --cache-dir) if set, else `CACHE_DIR`."""
    return Path(given) if str(given) else CACHE_DIR


def cache_file(spec: GraphSpec, given: str | Path = "") -> Path:
    """Where the set for ``spec`` is cached (keyed by its parameters)."""
    return cache_dir(given) / f"graphs-{spec.family}-{spec.count}-{spec.key()}.npz"


def load_or_generate(spec: GraphSpec, cache: str | Path = "") -> GraphSet:
    """Return the set for ``spec``, from the cache (`cache_dir`) or generated and cached
    there (its size printed on stderr)."""
    path = cache_file(spec, cache)
    if path.exists():
        with np.load(path) as z:
            gs = GraphSet(spec)
            for n in json.loads(str(z["sizes"])):
                gs.adj[n], gs.lam2[n], gs.pos[n] = z[f"adj{n}"], z[f"lam{n}"], z[f"pos{n}"]
                gs.fam[n] = z[f"fam{n}"]
            return gs
    gs = generate(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"sizes": np.asarray(json.dumps(sorted(gs.adj)))}
    for n in gs.adj:
        arrays[f"adj{n}"], arrays[f"lam{n}"], arrays[f"pos{n}"] = gs.adj[n], gs.lam2[n], gs.pos[n]
        arrays[f"fam{n}"] = gs.fam[n]
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **arrays)  # type: ignore[arg-type]  # numpy stubs read **kw as allow_pickle
    tmp.replace(path)
    print(f"cached {spec.count} graphs in {path} ({path.stat().st_size / 1e6:.1f} MB)",
          file=sys.stderr)  # fmt: skip
    return gs
