"""What global statistics explain of ln lambda_2 on random geometric teams (issue 10).

    .venv/bin/python benchmarks/global_stats_fit.py [--count 6000] [--family rgg]

A least-squares fit of ln lambda_2 on statistics of the whole team, which no robot knows at
the start but which flooding (the agreement, docs/protocol.md) could hand every robot: size
and degrees (ln n, ln of the mean, max and min degree, ln n x ln mean degree), then the hop
diameter, then also the radius and the mean hop distance. Fit on half of fresh graphs of the
general distribution (4-100 robots, mean degree from 1.2 ln n + 1 to 14, arenas up to 4:1),
scored on the other half: median / 90th percentile of |est - lambda_2| / lambda_2 per size
bucket. It says how much of the error is size and density, and how much is shape.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.sparse.csgraph import shortest_path

from trainer.data import GraphSpec, generate

BUCKETS = ((4, 6), (7, 12), (13, 25), (26, 50), (51, 100))
SETS = {
    "size + degrees": [0, 1, 2, 3, 4, 8],
    "+ diameter": [0, 1, 2, 3, 4, 5, 8],
    "+ diameter, radius, mean distance": list(range(9)),
}


def features(adj: np.ndarray) -> list[float]:
    n = adj.shape[0]
    deg = adj.sum(1)
    hops = shortest_path(adj, unweighted=True)
    ecc = hops.max(1)
    mean_hops = hops.sum() / (n * (n - 1))
    return [1.0, np.log(n), np.log(deg.mean()), np.log(deg.max()), np.log(deg.min()),
            np.log(ecc.max()), np.log(ecc.min()), np.log(mean_hops),
            np.log(n) * np.log(deg.mean())]  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=6000, help="graphs (half fit, half scored)")
    p.add_argument("--family", default="rgg", choices=("rgg", "er", "ws"))
    p.add_argument("--seed", type=int, default=11)
    ns = p.parse_args()
    spec = GraphSpec(ns.family, tuple(range(4, 101)), ns.count, ns.seed, degree=(0, 14), aspect=4)
    gs = generate(spec)
    rows, y, sizes = [], [], []
    for n, stack in gs.adj.items():
        for g in range(stack.shape[0]):
            rows.append(features(stack[g].astype(np.float64)))
            y.append(np.log(gs.lam2[n][g]))
            sizes.append(n)
    x, ly, nn = np.array(rows), np.array(y), np.array(sizes)
    fit = np.arange(len(ly)) % 2 == 0
    print(f"{ns.family}, {len(ly)} graphs: median / p90 relative error on the held-out half")
    print(f"{'statistics':36s}" + "".join(f"{f'{lo}-{hi}':>14s}" for lo, hi in BUCKETS))
    for name, cols in SETS.items():
        coef, *_ = np.linalg.lstsq(x[fit][:, cols], ly[fit], rcond=None)
        rel = np.abs(np.exp(x[~fit][:, cols] @ coef - ly[~fit]) - 1.0)
        held = nn[~fit]
        cells = []
        for lo, hi in BUCKETS:
            r = rel[(held >= lo) & (held <= hi)]
            cells.append(f"{np.median(r):6.3f}/{np.quantile(r, 0.9):5.2f}")
        print(f"{name:36s}" + "".join(f"{c:>14s}" for c in cells))


if __name__ == "__main__":
    main()
