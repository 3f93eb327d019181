"""Random connected team topologies with exact lambda_2 labels, batched and cached.

    python -m trainer data --count 100000 --family rgg     # build (or reuse) a cached set

Families:
  rgg  random geometric graph: robots uniform in the unit square, a link where the
       distance is below ``radius`` (the radio range). The default.
  er   Erdos-Renyi G(n, p).
Disconnected draws are rejected. Labels are the second-smallest eigenvalue of the
Laplacian L = D - A in float64, from one batched ``numpy.linalg.eigvalsh`` per chunk.
A set is stored grouped by graph size so that batches need no padding.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

FAMILIES = ("rgg", "er")
CONNECTED_TOL = 1e-9


@dataclass(frozen=True)
class GraphSpec:
    """How a set of graphs is drawn; every field is recorded in datasets and weights."""

    family: str = "rgg"
    sizes: tuple[int, ...] = (9, 10, 11)
    count: int = 100_000
    seed: int = 0
    radius: float = 0.45  # rgg: radio range in the unit square
    p: float = 0.3  # er: link probability

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {FAMILIES}, not {self.family!r}")
        if not self.sizes or min(self.sizes) < 2:
            raise ValueError(f"sizes must be >= 2, got {self.sizes}")
        if self.count < 1:
            raise ValueError("count must be >= 1")

    def key(self) -> str:
        blob = json.dumps(asdict(self), sort_keys=True).encode()
        return hashlib.sha256(blob).hexdigest()[:16]


@dataclass
class GraphSet:
    """Graphs grouped by size: ``adj[n]`` is uint8 [B, n, n], ``lam2[n]`` float64 [B]."""

    spec: GraphSpec
    adj: dict[int, np.ndarray] = field(default_factory=dict)
    lam2: dict[int, np.ndarray] = field(default_factory=dict)
    pos: dict[int, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return sum(len(v) for v in self.lam2.values())

    def all_labels(self) -> np.ndarray:
        return np.concatenate([self.lam2[n] for n in sorted(self.lam2)])


def laplacian(adj: np.ndarray) -> np.ndarray:
    """L = D - A for one [n, n] or a batch [B, n, n] of adjacency matrices."""
    a = np.asarray(adj, dtype=np.float64)
    deg = a.sum(axis=-1)
    return deg[..., :, None] * np.eye(a.shape[-1]) - a


def algebraic_connectivity(adj: np.ndarray) -> np.ndarray:
    """lambda_2 of each graph (float64); 0 for a disconnected graph up to rounding."""
    ev = np.linalg.eigvalsh(laplacian(adj))
    return ev[..., 1]


def _draw(spec: GraphSpec, n: int, k: int, rng: np.random.Generator):
    if spec.family == "rgg":
        pos = rng.random((k, n, 2))
        d2 = ((pos[:, :, None, :] - pos[:, None, :, :]) ** 2).sum(-1)
        adj = d2 < spec.radius**2
    else:
        pos = np.zeros((k, n, 2))
        upper = np.triu(rng.random((k, n, n)) < spec.p, 1)
        adj = upper | upper.transpose(0, 2, 1)
    adj[:, np.arange(n), np.arange(n)] = False
    return adj.astype(np.uint8), pos.astype(np.float32)


def generate(spec: GraphSpec, chunk: int = 20_000) -> GraphSet:
    """Draw ``spec.count`` connected graphs, sizes uniform over ``spec.sizes``."""
    rng = np.random.default_rng(spec.seed)
    sizes = rng.choice(np.asarray(spec.sizes), size=spec.count)
    out = GraphSet(spec)
    for n in sorted(set(int(s) for s in sizes)):
        need = int((sizes == n).sum())
        adjs, lams, poss = [], [], []
        have = 0
        while have < need:
            adj, pos = _draw(spec, n, min(chunk, 2 * (need - have) + 64), rng)
            lam = algebraic_connectivity(adj)
            ok = lam > CONNECTED_TOL
            adjs.append(adj[ok])
            lams.append(lam[ok])
            poss.append(pos[ok])
            have += int(ok.sum())
        out.adj[n] = np.concatenate(adjs)[:need]
        out.lam2[n] = np.concatenate(lams)[:need]
        out.pos[n] = np.concatenate(poss)[:need]
    return out


def load_or_generate(spec: GraphSpec, cache_dir: str | Path = "data/cache") -> GraphSet:
    """Return the set for ``spec``, from the on-disk cache keyed by its parameters."""
    path = Path(cache_dir) / f"graphs-{spec.family}-{spec.count}-{spec.key()}.npz"
    if path.exists():
        with np.load(path) as z:
            gs = GraphSet(spec)
            for n in json.loads(str(z["sizes"])):
                gs.adj[n], gs.lam2[n], gs.pos[n] = z[f"adj{n}"], z[f"lam{n}"], z[f"pos{n}"]
            return gs
    gs = generate(spec)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {"sizes": np.asarray(json.dumps(sorted(gs.adj)))}
    for n in gs.adj:
        arrays[f"adj{n}"], arrays[f"lam{n}"], arrays[f"pos{n}"] = gs.adj[n], gs.lam2[n], gs.pos[n]
    tmp = path.with_name(path.stem + ".tmp.npz")
    np.savez(tmp, **arrays)  # type: ignore[arg-type]  # numpy stubs read **kw as allow_pickle
    tmp.replace(path)
    return gs
