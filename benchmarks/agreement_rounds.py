"""Rounds to agree on the mean of the robots' readouts: flooding against average consensus.

    .venv/bin/python benchmarks/agreement_rounds.py [topologies/*.json]

For each topology: the rounds flooding needs (every robot stops after its eccentricity + 1
rounds, so the team takes diameter + 1; exact: every robot ends with every readout, the
choice agent/runtime.py makes) and the rounds plain average consensus with Metropolis
weights (w_ij = 1 / (1 + max(d_i, d_j)); Xiao and Boyd 2004) needs to bring every robot
within 1e-9 of the mean, from the worst case of its contraction rate
rho = max |eigenvalue of W - 11^T/n|: ceil(ln(1e-9) / ln(rho)) (for readouts of order 1).
Also printed: the bytes of the largest agree message (every readout known).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from agent import wire
from orchestrator.formats import load_topology

REPO = Path(__file__).resolve().parents[1]


def hops(adj: np.ndarray) -> np.ndarray:
    """All-pairs hop distances by breadth-first search."""
    n = len(adj)
    d = np.full((n, n), -1)
    for s in range(n):
        d[s, s], frontier, k = 0, [s], 0
        while frontier:
            k += 1
            nxt = [int(w) for v in frontier for w in np.flatnonzero(adj[v]) if d[s, w] < 0]
            for w in set(nxt):
                d[s, w] = k
            frontier = list(set(nxt))
    return d


def metropolis_rounds(adj: np.ndarray, tol: float = 1e-9) -> int:
    deg = adj.sum(axis=1)
    w = adj / (1.0 + np.maximum(deg[:, None], deg[None, :]))
    w = w + np.diag(1.0 - w.sum(axis=1))
    n = len(adj)
    rho = float(np.max(np.abs(np.linalg.eigvalsh(w - np.ones((n, n)) / n))))
    return math.ceil(math.log(tol) / math.log(rho))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("files", nargs="*", type=Path, help="topology files (default: topologies/)")
    files = p.parse_args().files or sorted((REPO / "topologies").glob("*.json"))
    print(f"{'topology':>10} {'robots':>6} {'diameter':>8} {'flooding':>8} {'consensus':>9}  bytes")
    for f in files:
        topo = load_topology(f)
        adj = topo.adjacency()
        diam = int(hops(adj).max())
        msg = wire.Agree("r", topo.ids[0], 8, {i: 0.5 for i in topo.ids}, final=True)
        size = len(wire.encode(msg))
        print(
            f"{topo.name:>10} {len(topo):>6} {diam:>8} {diam + 1:>8} "
            f"{metropolis_rounds(adj):>9}  {size}"
        )


if __name__ == "__main__":
    main()
