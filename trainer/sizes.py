"""Relative error of lambda_2 estimators by team size and graph family, on fresh graphs.

    python -m trainer sizes weights/general.l2w weights/local-T8.l2w
    python -m trainer sizes weights/general.l2w --sizes 10 50 --count-per-size 50 --csv out.csv

The shared evaluation harness of the general model (weights/README.md's size table, the
goal benchmark ``benchmarks/general_goal.py``). For each family and size it draws
``count_per_size`` connected graphs with the general training distribution (mean degree
from 1.2 ln n + 1 to min(14, n - 1), rgg arenas up to 4:1; trainer/data.py) from their own
seed (``seed + 7919 n + 104729 family index``: never a training or validation seed), runs
every estimator on every graph and reports, per robot and graph, the relative error
|estimate - lambda_2| / lambda_2: its median and 90th percentile, and the MAE. Each weights
file gives two rows: ``local`` (every robot's own estimate after T rounds) and ``agreed``
(the team estimate the robots agree on by flooding: to_estimate of the mean readout, exact
in a fault-free connected team; agent/runtime.py). ``constant`` predicts one value for every
team. Graph g of a set gets the random inputs a real run with ``--seed g`` would draw
(robots named "0".."n-1"; agent/inputs.py).
"""

from __future__ import annotations

import argparse
import csv
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trainer.cli import add_dataclass_args, arg, dataclass_from_args, print_table
from trainer.data import FAMILY_CODE, GraphSet, GraphSpec, generate

SIZES = (4, 6, 8, 10, 15, 20, 30, 50, 75, 100)
#: lambda_2 -> (local [B, n], agreed [B]) for a batch of graphs of one size
Estimate = Callable[[np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]


@dataclass
class SizeConfig:
    """Options of `python -m trainer sizes` (each is a --flag)."""

    sizes: tuple[int, ...] = arg(SIZES, "team sizes to draw")
    family: tuple[str, ...] = arg(("rgg", "er", "ws"), "graph families")
    count_per_size: int = arg(100, "graphs per family and size")
    seed: int = arg(424242, "base seed of the fresh graphs")
    degree: tuple[float, ...] = arg((0.0, 14.0), "mean degree LO HI (LO 0: 1.2 ln n + 1)")
    aspect: float = arg(4.0, "rgg: largest arena width/height")
    constant: float = arg(0.0, "the constant predictor's value (0: median of the graphs drawn)")
    csv: str = arg("", "also write the rows to this CSV file")


@dataclass(frozen=True)
class Row:
    """One estimator (local or agreed) on the graphs of one family and size."""

    family: str
    size: int
    estimator: str
    median_rel: float
    p90_rel: float
    mae: float
    graphs: int


def fresh_sets(cfg: SizeConfig) -> dict[tuple[str, int], GraphSet]:
    """The graphs, one set per (family, size)."""
    out = {}
    for family in cfg.family:
        for n in cfg.sizes:
            seed = cfg.seed + 7919 * n + 104729 * FAMILY_CODE[family]
            spec = GraphSpec(
                family, (n,), cfg.count_per_size, seed, degree=cfg.degree, aspect=cfg.aspect
            )
            out[(family, n)] = generate(spec)
    return out


def gnn_estimator(path: str | Path) -> Estimate:
    """A weights file as a batch estimator (the torch model: equal to the agents' numpy one,
    tests/agent/test_agent_parity.py); graph g gets the random inputs of run seed g."""
    import torch

    from agent.inputs import random_inputs
    from trainer.export import model_from_weights

    model = model_from_weights(path)
    k = model.config.random_inputs

    def run(adj: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = adj.shape[1]
        ids = [str(i) for i in range(n)]
        rand = None
        if k:
            rand = torch.from_numpy(np.stack([random_inputs(int(s), ids, k) for s in seeds]))
        with torch.no_grad():
            a = torch.from_numpy(adj.astype(np.float32))
            r = None if rand is None else rand.float()
            if model.config.readout == "global":
                team = model.to_estimate(model(a, r).double()).numpy()
                return np.repeat(team[:, None], n, axis=1), team
            out, pooled = (x.double() for x in model.readouts(a, r))
        local = model.to_estimate(out).numpy()
        agreed = model.to_estimate(pooled.mean(dim=1)).numpy()
        return local, agreed

    return run


def auto_estimator(
    specialised: Sequence[tuple[str | Path, Estimate]], fallback: Estimate, general: str | Path
) -> Estimate:
    """What ``orchestrator run --weights auto`` gives: per graph the paper model (the one
    (weights file, its estimator) of ``specialised``) where agent/weights.py `choose_auto`
    picks it, else ``fallback`` (the general model, file ``general``)."""
    from agent.weights import choose_auto, load_weights

    ((paper_path, paper_fn),) = specialised
    paper, gen = load_weights(paper_path), load_weights(general)

    def run(adj: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        outs = [paper_fn(adj, seeds), fallback(adj, seeds)]
        local, agreed = outs[1][0].copy(), outs[1][1].copy()
        for g in range(adj.shape[0]):
            if choose_auto(paper, gen, adj[g])[0] == "paper":
                local[g], agreed[g] = outs[0][0][g], outs[0][1][g]
        return local, agreed

    return run


#: the median lambda_2 of a training set, by its key (`GraphSpec.key`): the constant
#: predictor's value, stored so that no command regenerates a training set to get it (the
#: general model's, 100,000 graphs of 4-100 robots, is 373 MB cached; its median is the
#: one weights/README.md quotes, of the whole set)
#: the median lambda_2 of training sets, by GraphSpec key: weights/general.l2w's GRU's set
#: (mixf, 40,000 graphs of 4-100 robots) and the epoch-57 GRU's (mix, 100,000)
TRAINING_MEDIANS = {"89953d527546aafb": 0.2703, "142befdada2c458f": 1.2838}
#: graphs drawn (in memory, never cached) for the median of a training set not listed above
MEDIAN_SAMPLE = 2_000


def training_median(path: str | Path, cache: str | Path = "") -> float:
    """The median lambda_2 of the training set recorded in a weights file's provenance (the
    constant predictor of the size tables and the sweeps): `TRAINING_MEDIANS`, else the
    cached set if it is in the cache already, else the median of `MEDIAN_SAMPLE` graphs
    drawn from the set's distribution with its seed (in memory: nothing is written)."""
    from dataclasses import replace

    from agent.weights import load_weights
    from trainer.data import cache_file, generate, load_or_generate

    spec = GraphSpec.from_record(load_weights(path).provenance["train_data"])
    if spec.key() in TRAINING_MEDIANS:
        return TRAINING_MEDIANS[spec.key()]
    if cache_file(spec, cache).exists():
        gs = load_or_generate(spec, cache)
    else:
        gs = generate(replace(spec, count=min(spec.count, MEDIAN_SAMPLE)))
    return float(np.median(gs.all_labels()))


def constant_estimator(value: float) -> Estimate:
    def run(adj: np.ndarray, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.full(adj.shape[:2], value), np.full(adj.shape[0], value)

    return run


def rel_stats(est: np.ndarray, lam2: np.ndarray) -> tuple[float, float, float]:
    """(median, 90th percentile over graphs of the relative error |est - lambda_2| /
    lambda_2, MAE over every entry). Per graph: ``est`` [B] (one estimate per graph: the
    agreed one) gives each graph's error; ``est`` [B, n] (every robot's own) each graph's
    median over its robots. A user runs one team at a time: per-graph statistics are what
    they meet (pooling robots lets the big teams' many robots hide the small ones)."""
    y = lam2 if est.ndim == 1 else lam2[:, None]
    err = np.abs(est - y)
    rel = err / y
    per_graph = rel if rel.ndim == 1 else np.median(rel, axis=1)
    return float(np.median(per_graph)), float(np.quantile(per_graph, 0.9)), float(err.mean())


def evaluate(
    estimators: dict[str, Estimate], sets: dict[tuple[str, int], GraphSet], seed: int = 0
) -> list[Row]:
    """Rows for every estimator (``name/local`` and ``name/agreed``) on every set."""
    rows = []
    for (family, n), gs in sets.items():
        adj, lam2 = gs.adj[n], gs.lam2[n]
        seeds = seed + np.arange(len(lam2))
        for name, fn in estimators.items():
            local, agreed = fn(adj, seeds)
            for kind, est in (("local", local), ("agreed", agreed)):
                med, p90, mae = rel_stats(est, lam2)
                label = name if name == "constant" else f"{name}/{kind}"
                if name == "constant" and kind == "agreed":
                    continue
                rows.append(Row(family, n, label, med, p90, mae, len(lam2)))
    return rows


def format_table(rows: Sequence[Row]) -> str:
    """One block per family: a line per size; median / p90 relative error and MAE per column."""
    names = list(dict.fromkeys(r.estimator for r in rows))
    width = max(22, *(len(n) + 2 for n in names))
    lines = []
    for family in dict.fromkeys(r.family for r in rows):
        cell = {(r.size, r.estimator): r for r in rows if r.family == family}
        sizes = sorted({r.size for r in rows if r.family == family})
        lines.append(
            f"family {family}: median / p90 relative error, MAE ({rows[0].graphs} graphs per size)"
        )
        lines.append("size " + "".join(f"{n:>{width}s}" for n in names))
        for s in sizes:
            vals = [cell[(s, n)] for n in names]
            lines.append(
                f"{s:4d} "
                + "".join(
                    f"{f'{v.median_rel:.3f} / {v.p90_rel:.3f} {v.mae:.4f}':>{width}s}" for v in vals
                )
            )
    return "\n".join(lines)


def write_csv(rows: Sequence[Row], path: str | Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["family", "size", "estimator", "median_rel", "p90_rel", "mae", "graphs"])
        for r in rows:
            w.writerow(
                [
                    r.family,
                    r.size,
                    r.estimator,
                    f"{r.median_rel:.6f}",
                    f"{r.p90_rel:.6f}",
                    f"{r.mae:.6f}",
                    r.graphs,
                ]
            )


def run_table(paths: Sequence[str | Path], cfg: SizeConfig) -> list[Row]:
    """The rows for these weights files and the constant predictor."""
    sets = fresh_sets(cfg)
    value = cfg.constant or float(
        np.median(np.concatenate([g.all_labels() for g in sets.values()]))
    )
    estimators: dict[str, Estimate] = {Path(p).stem: gnn_estimator(p) for p in paths}
    estimators["constant"] = constant_estimator(value)
    return evaluate(estimators, sets)


def _cmd(ns: argparse.Namespace) -> int:
    cfg = dataclass_from_args(SizeConfig, ns)
    rows = run_table(ns.weights, cfg)
    print_table(format_table(rows), cfg.csv, lambda path: write_csv(rows, path))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "sizes", help="relative error by team size and family on fresh graphs (general model)"
    )
    p.add_argument("weights", nargs="*", help="weights files (.l2w)")
    add_dataclass_args(p, SizeConfig)
    p.set_defaults(fn=_cmd)
