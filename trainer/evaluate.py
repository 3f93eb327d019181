"""Evaluate weights files on fresh graphs of every size: paper L1 and MAE, beside a constant.

    python -m trainer evaluate weights/local-T8.l2w weights/global-T8.l2w
    python -m trainer evaluate weights/*.l2w --sizes 4 20 --family rgg er --csv eval.csv

For each family and each size n in the range, ``--count-per-size`` connected graphs of
exactly n nodes are drawn with their own seed (``--seed`` + 7919 n, never the training
seed 0 or the validation seed 1,000,003). Each model reports the paper's
L1 = MAE / 2 and the plain mean absolute error over robots and graphs. The
``constant`` column predicts ``CONSTANT_LAMBDA2`` for every robot: the mean lambda_2 of the
default validation set (10,000 rgg graphs, |V| in {9, 10, 11}, radius 0.45, seed 1,000,003;
the training set's mean is 0.7460).
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from trainer.cli import add_dataclass_args, arg, dataclass_from_args, print_table
from trainer.data import GraphSet, GraphSpec, generate

CONSTANT_LAMBDA2 = 0.7522893763406557
CONSTANT = "constant"
TRAINING_SIZES = (9, 10, 11)


@dataclass
class EvalConfig:
    """Options of `python -m trainer evaluate` (each is a --flag)."""

    sizes: tuple[int, ...] = arg((4, 20), "LO [HI]: every graph size from LO to HI, inclusive")
    family: tuple[str, ...] = arg(("rgg",), "graph families: rgg, er")
    count_per_size: int = arg(1000, "graphs per family and size")
    seed: int = arg(12345, "base seed of the fresh graphs")
    radius: float = arg(0.45, "rgg radio range in the unit square")
    p: float = arg(0.3, "er link probability")
    batch_size: int = arg(1000, "graphs per forward pass")
    csv: str = arg("", "also write the rows to this CSV file")


@dataclass(frozen=True)
class Row:
    """One model on the graphs of one family and size."""

    family: str
    size: int
    model: str
    l1: float
    mae: float
    graphs: int


def size_range(sizes: tuple[int, ...]) -> list[int]:
    """``(LO,)`` or ``(LO, HI)`` -> [LO, ..., HI]."""
    if len(sizes) not in (1, 2) or sizes[0] > sizes[-1] or sizes[0] < 2:
        raise ValueError(f"--sizes takes LO [HI] with 2 <= LO <= HI, got {list(sizes)}")
    return list(range(sizes[0], sizes[-1] + 1))


def eval_sets(cfg: EvalConfig) -> dict[tuple[str, int], GraphSet]:
    """The fresh graphs, one set per (family, size)."""
    out = {}
    for family in cfg.family:
        for n in size_range(cfg.sizes):
            spec = GraphSpec(
                family, (n,), cfg.count_per_size, cfg.seed + 7919 * n, cfg.radius, cfg.p
            )
            out[(family, n)] = generate(spec)
    return out


def model_names(paths: list[Path]) -> list[str]:
    """Column names: the file stems, or the paths where stems collide."""
    stems = [p.stem for p in paths]
    return stems if len(set(stems)) == len(stems) else [str(p) for p in paths]


def constant_row(family: str, n: int, gs: GraphSet) -> Row:
    mae = float(np.abs(gs.all_labels() - CONSTANT_LAMBDA2).mean())
    return Row(family, n, CONSTANT, 0.5 * mae, mae, len(gs))


def evaluate_files(paths: list[Path], cfg: EvalConfig) -> list[Row]:
    """Rows for the constant predictor and every weights file on every (family, size)."""
    from trainer.export import model_from_weights
    from trainer.train import TorchGraphs, evaluate

    models = [model_from_weights(p) for p in paths]
    rows = []
    for (family, n), gs in eval_sets(cfg).items():
        rows.append(constant_row(family, n, gs))
        data = TorchGraphs(gs)
        for name, model in zip(model_names(paths), models, strict=True):
            l1, mae = evaluate(model, data, cfg.batch_size)
            rows.append(Row(family, n, name, l1, mae, len(gs)))
    return rows


def format_table(rows: list[Row]) -> str:
    """One block per family: a line per size, an L1 and an MAE column per model."""
    lines = []
    names = list(dict.fromkeys(r.model for r in rows))
    for family in dict.fromkeys(r.family for r in rows):
        fam = [r for r in rows if r.family == family]
        cell = {(r.size, r.model): r for r in fam}
        sizes = sorted({r.size for r in fam})
        width = max(15, *(len(n) for n in names))
        lines.append(f"family {family}: {fam[0].graphs} graphs per size; L1 = MAE / 2")
        lines.append("size  " + " ".join(f"{n:>{width}s}" for n in names))
        lines.append("      " + " ".join(f"{'L1':>{width - 8}s}  {'MAE':>6s}" for _ in names))
        for s in sizes:
            mark = "*" if s in TRAINING_SIZES else " "
            vals = [cell[(s, n)] for n in names]
            lines.append(
                f"{s:4d}{mark} " + " ".join(f"{v.l1:{width - 8}.4f}  {v.mae:6.4f}" for v in vals)
            )
        means = [np.mean([cell[(s, n)].mae for s in sizes]) for n in names]
        lines.append("mean  " + " ".join(f"{m / 2:{width - 8}.4f}  {m:6.4f}" for m in means))
        lines.append("(* training sizes)")
    return "\n".join(lines)


def write_csv(rows: list[Row], path: str | Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["family", "size", "model", "l1", "mae", "graphs"])
        for r in rows:
            w.writerow([r.family, r.size, r.model, f"{r.l1:.6f}", f"{r.mae:.6f}", r.graphs])


def _cmd(ns: argparse.Namespace) -> int:
    from agent.weights import WeightsError

    cfg = dataclass_from_args(EvalConfig, ns)
    paths = [Path(p) for p in ns.weights]
    try:
        rows = evaluate_files(paths, cfg)
    except WeightsError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print_table(format_table(rows), cfg.csv, lambda path: write_csv(rows, path))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser(
        "evaluate", help="evaluate weights files on fresh graphs of every size, print a table"
    )
    p.add_argument("weights", nargs="+", help="weights files (.l2w)")
    add_dataclass_args(p, EvalConfig)
    p.set_defaults(fn=_cmd)
