"""The general model against its goals (issue 10, point 6): prints every figure and a verdict.

    .venv/bin/python benchmarks/general_goal.py [--weights weights/general.l2w] [--real]

On fresh graphs of the general distribution (trainer/sizes.py), for the local estimate and,
separately, the agreed one:

* random geometric teams at every size in ``--sizes`` (default 4-100 in 15 steps): median
  relative error <= 10 % and 90th percentile <= 25 % at each size;
* Erdos-Renyi and Watts-Strogatz teams: median <= 20 % at each size;
* the shipped topologies/rgg50.json (run seed 0): team MAE <= 0.03;
* the paper's validation set (10,000 rgg graphs of 9-11 robots, radius 0.45, seed 1,000,003):
  MAE no worse than 1.5 x the paper-faithful local-T8's 0.0123.

``--auto`` scores what ``orchestrator run --weights auto`` (the default) gives: the paper's
local-T8 on the graphs inside its training envelope, the ``--weights`` model on the others.
``--real`` also runs real teams (one process per robot, default settings) of 10, 50 and 100
robots and prints the wall time per estimate: the rounds' time from the start signal to the
last result (model rounds and agreement rounds), beside the error.
"""

from __future__ import annotations

import argparse
import math
import tempfile
from pathlib import Path

import numpy as np

from agent.inputs import random_inputs
from agent.model import NumpyGNN
from agent.weights import load_weights
from orchestrator.formats import load_topology
from trainer.data import GraphSpec, load_or_generate
from trainer.sizes import Estimate, SizeConfig, auto_estimator, evaluate, fresh_sets, gnn_estimator

REPO = Path(__file__).resolve().parents[1]
SIZES = (4, 5, 6, 8, 10, 12, 15, 20, 25, 30, 40, 50, 60, 75, 100)
PAPER_LOCAL_T8 = 0.0123
PAPER = REPO / "weights" / "local-T8.l2w"


def topology_mae(weights: Path, name: str) -> tuple[float, float]:
    """(local MAE, agreed |error|) of a shipped topology, run seed 0."""
    topo = load_topology(REPO / "topologies" / f"{name}.json")
    model = NumpyGNN(load_weights(weights))
    k = model.config.random_inputs
    adj = topo.adjacency()
    h = model.final_states(adj, random_inputs(0, topo.ids, k) if k else None)
    hops = model.hop_inputs(adj)
    local = np.asarray(model.to_estimate(model.readout_local(h, hops)))
    pooled = np.asarray(model.agree_value(h, hops))
    agreed = float(model.to_estimate(float(pooled.mean())))
    lam = topo.lambda2()
    return float(np.abs(local - lam).mean()), abs(agreed - lam)


def estimator(weights: Path, auto: bool) -> Estimate:
    if not auto:
        return gnn_estimator(weights)
    return auto_estimator([(PAPER, gnn_estimator(PAPER))], gnn_estimator(weights), weights)


def paper_val_mae(weights: Path, cache_dir: str, auto: bool) -> tuple[float, float]:
    gs = load_or_generate(GraphSpec(count=10_000, seed=1_000_003), cache_dir)
    fn = estimator(weights, auto)
    errs_l, errs_a, count = 0.0, 0.0, 0
    for n in gs.adj:
        local, agreed = fn(gs.adj[n], np.arange(len(gs.lam2[n])))
        errs_l += float(np.abs(local - gs.lam2[n][:, None]).mean(axis=1).sum())
        errs_a += float(np.abs(agreed - gs.lam2[n]).sum())
        count += len(gs.lam2[n])
    return errs_l / count, errs_a / count


def real_runs(weights: Path) -> list[str]:
    from orchestrator.generate import random_geometric
    from orchestrator.team import Team

    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for n in (10, 50, 100):
            topo = random_geometric(n, math.sqrt(8.0 / (math.pi * n)), seed=n, max_tries=10_000)
            s = Team(topo, weights=weights, runs_dir=Path(tmp), picture=False).run()
            agree, t = s["agreement"], s["timings"]
            agreed_mae = agree["mae"] if agree["mae"] is not None else float("nan")
            out.append(
                f"  real team of {n}: status {s.status}, rounds {t['rounds_s']:.2f} s "
                f"(median round {t['round_median_ms']:.1f} ms), local MAE {s['mae']:.4f}, "
                f"agreed MAE {agreed_mae:.4f}, true lambda_2 {s['true_lambda2']:.4f}"
            )
            print(out[-1], flush=True)
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--weights", type=Path, default=REPO / "weights" / "general.l2w")
    p.add_argument("--sizes", type=int, nargs="+", default=list(SIZES))
    p.add_argument("--count", type=int, default=100, help="graphs per family and size")
    p.add_argument(
        "--cache-dir", default="", help="dataset cache ('': data/cache/ in the checkout)"
    )
    p.add_argument("--real", action="store_true", help="also time real teams of 10, 50, 100")
    p.add_argument("--auto", action="store_true", help="score --weights auto (the default)")
    ns = p.parse_args()
    cfg = SizeConfig(sizes=tuple(ns.sizes), count_per_size=ns.count)
    name = "auto" if ns.auto else ns.weights.stem
    rows = evaluate({name: estimator(ns.weights, ns.auto)}, fresh_sets(cfg))
    verdict: list[str] = []
    for kind in ("local", "agreed"):
        print(f"\n{kind} estimate ({ns.count} graphs per family and size)")
        print(f"{'family':>6} {'robots':>6} {'median':>7} {'p90':>7} {'MAE':>7}  goal")
        for r in rows:
            if r.estimator != f"{name}/{kind}":
                continue
            if r.family == "rgg":
                ok = r.median_rel <= 0.10 and r.p90_rel <= 0.25
                goal = "median <= 10 %, p90 <= 25 %"
            else:
                ok = r.median_rel <= 0.20
                goal = "median <= 20 %"
            if not ok:
                verdict.append(
                    f"{kind} {r.family} {r.size}: median {r.median_rel:.3f}, p90 {r.p90_rel:.3f}"
                )
            print(
                f"{r.family:>6} {r.size:>6} {r.median_rel:7.3f} {r.p90_rel:7.3f} {r.mae:7.4f}  "
                f"{'met' if ok else 'NOT met'} ({goal})"
            )
    local_mae, agreed_err = topology_mae(ns.weights, "rgg50")
    print(f"\nrgg50: local MAE {local_mae:.4f}, agreed |error| {agreed_err:.4f} (goal <= 0.03)")
    for label, v in (("local", local_mae), ("agreed", agreed_err)):
        if v > 0.03:
            verdict.append(f"rgg50 {label} {v:.4f} > 0.03")
    pl, pa = paper_val_mae(ns.weights, ns.cache_dir, ns.auto)
    bound = 1.5 * PAPER_LOCAL_T8
    print(f"paper validation set: local MAE {pl:.4f}, agreed MAE {pa:.4f} (goal <= {bound:.4f})")
    for label, v in (("local", pl), ("agreed", pa)):
        if v > bound:
            verdict.append(f"paper validation {label} MAE {v:.4f} > {bound:.4f}")
    if ns.real:
        print("\nwall time per estimate (real processes):")
        real_runs(Path("auto") if ns.auto else ns.weights)
    print(f"\ngoals not met: {len(verdict)}")
    for line in verdict:
        print(f"  {line}")


if __name__ == "__main__":
    main()
