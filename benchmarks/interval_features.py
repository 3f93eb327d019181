"""Which robot-known features narrow the agreed estimate's error bar: the choice behind
agent/interval.py's buckets.

    .venv/bin/python benchmarks/interval_features.py [--weights weights/general.l2w]

On 3,000 fresh `mixf` graphs of 4-100 robots (trainer/data.py, seed 4,000,037), the residual
ln lambda_2 - ln(agreed estimate) of the model, and, per choice of buckets (team size alone,
then size with each candidate feature split at its quartiles, then pairs), the mean over
graphs of the width of their bucket's 5 %-95 % residual range (ln units; buckets of fewer
than 20 graphs left out). Candidates: the spread of the robots' readouts (std of their ln
estimates), the spread of the degrees (std / mean), the share of robots of degree 1 or 2,
the largest degree over the mean.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def main() -> None:
    import torch

    from agent.interval import TINY
    from trainer.data import GraphSpec, load_or_generate
    from trainer.export import model_from_weights

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=REPO / "weights" / "general.l2w")
    p.add_argument("--count", type=int, default=3000)
    ns = p.parse_args()
    m = model_from_weights(ns.weights)
    spec = GraphSpec("mixf", tuple(range(4, 101)), ns.count, 4_000_037, degree=(0.0, 14.0),
                     aspect=4.0)  # fmt: skip
    gs = load_or_generate(spec)
    rows = []
    for n in sorted(gs.adj):
        adj, lam = gs.adj[n], gs.lam2[n]
        with torch.no_grad():
            _, pooled = (x.double() for x in m.readouts(torch.from_numpy(adj.astype(np.float32))))
        vals = np.log(np.maximum(m.to_estimate(pooled).numpy(), TINY))
        agreed = m.to_estimate(pooled.mean(1)).numpy()
        deg = adj.sum(2).astype(float)
        for g in range(len(adj)):
            d = deg[g]
            rows.append((n, vals[g].std(), d.std() / d.mean(), (d <= 2).mean(), d.max() / d.mean(),
                         np.log(lam[g]) - np.log(agreed[g])))  # fmt: skip
    r = np.array(rows)
    e = r[:, 5]

    def width(bins: np.ndarray) -> float:
        total = 0.0
        for b in np.unique(bins):
            x = e[bins == b]
            if len(x) >= 20:
                total += len(x) * (np.quantile(x, 0.95) - np.quantile(x, 0.05))
        return total / len(e)

    def q(x: np.ndarray) -> np.ndarray:
        return np.searchsorted(np.quantile(x, [0.25, 0.5, 0.75]), x, side="right")

    size = np.searchsorted([8, 16, 32, 64], r[:, 0], side="right")
    print(f"team size alone: {width(size):.2f}")
    names = {1: "readout spread", 2: "degree spread", 3: "low-degree share", 4: "max / mean degree"}
    for k, name in names.items():
        print(f"size and {name}: {width(size * 10 + q(r[:, k])):.2f}")
    for a, b in ((1, 2), (1, 3), (2, 3)):
        both = size * 100 + q(r[:, a]) * 10 + q(r[:, b])
        print(f"size, {names[a]} and {names[b]}: {width(both):.2f}")


if __name__ == "__main__":
    main()
