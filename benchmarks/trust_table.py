"""Per-graph accuracy of what `orchestrator run` gives, family by family, beside the exact
flood estimator's rounds and bytes: the figures of docs/trust.md.

    .venv/bin/python benchmarks/trust_table.py [--count 20] [--sizes 10 25 50 100]

For every family of agent/formations.py (and the trainer's rgg, er and ws beside them) and
every size, ``--count`` fresh connected graphs (seeded: ``--seed``), and per graph:

* the default learned estimate (``--weights auto``: the paper's local-T8 inside its envelope,
  the general model elsewhere; the batch form, equal to real runs): the agreed team estimate's
  relative error |est - lambda_2| / lambda_2, and the median over the graph's robots of their
  own estimates' relative error (``local``);
* the flood estimator's batch form (agent/flood.py `simulate`, the same code the robots run):
  whether every robot is exact to 1e-9, the rounds until every robot is exact (the hop
  diameter D), the rounds until the last robot stops, and the bytes each robot sends
  (every message encoded as on the wire).

Printed per family and size: the median and 90th percentile over graphs of each error, the
median hop diameter, the learned estimate's rounds (T + the agreement's eccentricity + 1,
the median over graphs), and the flood's; and the run's ``wide`` warning (the team's hop
diameter exceeds the chosen model's T: orchestrator/trust.py): on how many graphs it fires,
how many graphs missed by over 25 % without it ("silent"), and on how many of the graphs
whose agreed estimate is within 10 % it fired.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from agent import flood, formations
from agent.graphs import lambda2
from agent.weights import load_weights, range_reasons
from trainer.sizes import auto_estimator, gnn_estimator

REPO = Path(__file__).resolve().parents[1]
PAPER = REPO / "weights" / "local-T8.l2w"
GENERAL = REPO / "weights" / "general.l2w"
PAPER_STEPS = load_weights(PAPER).config.steps


def hop_eccentricities(adj: np.ndarray) -> np.ndarray:
    """Every robot's eccentricity in hops (breadth-first from each)."""
    n = len(adj)
    out = np.zeros(n, dtype=int)
    for s in range(n):
        dist = np.full(n, -1)
        dist[s] = 0
        frontier = np.zeros(n, dtype=bool)
        frontier[s] = True
        d = 0
        while frontier.any():
            d += 1
            nxt = adj[frontier].any(axis=0) & (dist < 0)
            dist[nxt] = d
            frontier = nxt
        out[s] = dist.max()
    return out


def one_graph(adj: np.ndarray, steps: int, estimate: object, paper_env: dict) -> dict[str, float]:
    n = len(adj)
    lam = lambda2(adj.astype(np.float64))
    ecc = hop_eccentricities(adj)
    if not range_reasons(adj, paper_env):  # --weights auto picks the paper's local-T8
        steps = PAPER_STEPS
    local, agreed = estimate(adj[None].astype(np.float64), np.array([0]))  # type: ignore[operator]
    ids = [str(i) for i in range(n)]
    t0 = time.perf_counter()
    out = flood.simulate(ids, adj, 4 * n + 8, count_bytes=True)
    exact = all(o.estimate is not None and abs(o.estimate - lam) <= 1e-9 for o in out.values())
    agreed_err = abs(float(agreed[0]) - lam) / lam
    wide = float(ecc.max() > steps)  # the run's "wide" warning (orchestrator/trust.py)
    return {
        "agreed": agreed_err,
        "wide": wide,
        "silent_miss": float(agreed_err > 0.25 and not wide),
        "false_alarm": float(agreed_err <= 0.10 and wide),
        "good": float(agreed_err <= 0.10),
        "local": float(np.median(np.abs(local[0] - lam) / lam)),
        "diameter": float(ecc.max()),
        "learned_rounds": float(steps + ecc.max() + 1),
        "flood_exact": float(exact),
        "flood_exact_rounds": float(max((o.exact_round or 0) + 1 for o in out.values())),
        "flood_rounds": float(max(o.rounds for o in out.values())),
        "flood_bytes": float(np.median([o.sent_bytes for o in out.values()])),
        "flood_msg_max": float(max(o.msg_bytes_max for o in out.values())),
        "flood_s": time.perf_counter() - t0,
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=20, help="graphs per family and size")
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50, 100])
    p.add_argument("--families", nargs="+", default=list(formations.FAMILIES))
    p.add_argument("--seed", type=int, default=2026)
    ns = p.parse_args()
    paper_env = load_weights(PAPER).envelope
    estimate = auto_estimator([(PAPER, gnn_estimator(PAPER))], gnn_estimator(GENERAL))
    steps = load_weights(GENERAL).config.steps
    print(
        f"{'family':>10} {'n':>4} {'graphs':>6}  {'agreed med':>10} {'p90':>6}  "
        f"{'local med':>9} {'p90':>6}  {'D':>4} {'learned rds':>11}  {'flood exact':>11} "
        f"{'rds exact':>9} {'rds stop':>8} {'bytes/robot':>11} {'msg max':>7}  "
        f"{'warned':>6} {'silent >25%':>11} {'warned <=10%':>12}",
        flush=True,
    )
    for fam in ns.families:
        for n in ns.sizes:
            rng = np.random.default_rng([ns.seed, n, formations.FAMILIES.index(fam)])
            rows = [one_graph(formations.draw(fam, n, rng)[0], steps, estimate, paper_env)
                    for _ in range(ns.count)]  # fmt: skip
            col = {k: np.array([r[k] for r in rows]) for k in rows[0]}

            def q(k: str, p: float = 50) -> float:
                return float(np.percentile(col[k], p))  # noqa: B023

            print(
                f"{fam:>10} {n:>4} {len(rows):>6}  {100 * q('agreed'):9.1f}% "
                f"{100 * q('agreed', 90):5.1f}%  {100 * q('local'):8.1f}% "
                f"{100 * q('local', 90):5.1f}%  {q('diameter'):4.0f} "
                f"{q('learned_rounds'):11.0f}  {int(col['flood_exact'].sum()):>5}/{len(rows):<5} "
                f"{q('flood_exact_rounds'):9.0f} {q('flood_rounds'):8.0f} "
                f"{q('flood_bytes'):11.0f} {col['flood_msg_max'].max():7.0f}  "
                f"{int(col['wide'].sum()):>6} {int(col['silent_miss'].sum()):>11} "
                f"{int(col['false_alarm'].sum()):>5}/{int(col['good'].sum()):<6}",
                flush=True,
            )


if __name__ == "__main__":
    main()
