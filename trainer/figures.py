"""Draw the paper's three figures as PNG files from weights files alone.

    python -m trainer figures                                   # weights/ -> docs/figures/
    python -m trainer figures --weights-dir weights --runs-dir runs --out docs/figures

  l1_vs_epoch.png    validation L1 against epoch for local/global x T = 2, 4, 8
                     (from each file's provenance["history"]; runs/<name>/metrics.csv
                     stands in for a weights file not written yet)
  l1_vs_size.png     L1 against graph size for the T = 8 models, training sizes shaded,
                     with the constant predictor; the numbers go to l1_vs_size.csv
  team8.png          one 8-robot random geometric team at its positions, each robot's
                     local T = 8 estimate on its node, the true lambda_2 in the title

A missing weights file skips its curve (or figure) with a one-line warning.
"""

from __future__ import annotations

import argparse
import csv
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from trainer.cli import add_dataclass_args, arg, dataclass_from_args
from trainer.data import GraphSpec, algebraic_connectivity, generate
from trainer.evaluate import CONSTANT, TRAINING_SIZES, EvalConfig, evaluate_files, write_csv

MODELS = [f"{r}-T{t}" for r in ("local", "global") for t in (2, 4, 8)]


@dataclass
class FigureConfig:
    """Options of `python -m trainer figures` (each is a --flag)."""

    weights_dir: str = arg("weights", "where <readout>-T<steps>.l2w live")
    runs_dir: str = arg("runs", "fallback epoch histories: runs/<name>/metrics.csv")
    out: str = arg("docs/figures", "output directory for the PNG files")
    sizes: tuple[int, ...] = arg((4, 20), "LO HI of the L1-against-size figure")
    count_per_size: int = arg(1000, "graphs per size in the L1-against-size figure")
    seed: int = arg(12345, "base seed of those graphs (as `evaluate`)")
    team_seed: int = arg(8, "seed of the 8-robot example team")
    dpi: int = arg(150, "PNG resolution")


def warn(msg: str) -> None:
    print(f"warning: {msg}", file=sys.stderr)


def _pyplot() -> Any:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def history(name: str, weights_dir: Path, runs_dir: Path) -> list[dict[str, float]] | None:
    """Epoch history of a model: its weights file's provenance, else its run's metrics.csv."""
    from agent.weights import WeightsError, load_weights

    path = weights_dir / f"{name}.l2w"
    if path.exists():
        try:
            hist = load_weights(path).provenance.get("history")
        except WeightsError as exc:
            warn(f"{exc}; skipping {name}")
            return None
        if hist:
            return [{k: float(v) for k, v in row.items()} for row in hist]
        warn(f"{path} has no provenance history; skipping {name}")
        return None
    metrics = runs_dir / name / "metrics.csv"
    if metrics.exists():
        warn(f"{path} missing; using {metrics} (training in progress?)")
        with open(metrics, newline="") as f:
            return [{k: float(v) for k, v in row.items()} for row in csv.DictReader(f)]
    warn(f"{path} missing; skipping {name}")
    return None


def figure_l1_vs_epoch(cfg: FigureConfig, out: Path) -> Path | None:
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    drawn = 0
    for name in MODELS:
        hist = history(name, Path(cfg.weights_dir), Path(cfg.runs_dir))
        if not hist:
            continue
        readout, t = name.split("-T")
        ax.plot(
            [h["epoch"] for h in hist],
            [h["val_l1"] for h in hist],
            linestyle="-" if readout == "local" else "--",
            color={"2": "tab:blue", "4": "tab:orange", "8": "tab:green"}[t],
            label=f"{readout}, T={t}",
        )
        drawn += 1
    if not drawn:
        plt.close(fig)
        warn("no epoch histories found; skipping l1_vs_epoch.png")
        return None
    ax.set_xlabel("Epoch")
    ax.set_ylabel("validation loss $\\mathcal{L}_1$ (= MAE / 2)")
    ax.set_yscale("log")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("Validation error during training")
    return _save(fig, out / "l1_vs_epoch.png", cfg.dpi)


def figure_l1_vs_size(cfg: FigureConfig, out: Path) -> Path | None:
    plt = _pyplot()
    names = ["local-T8", "global-T8"]
    paths = []
    for name in names:
        path = Path(cfg.weights_dir) / f"{name}.l2w"
        if path.exists():
            paths.append(path)
        else:
            warn(f"{path} missing; skipping its bars in l1_vs_size.png")
    if not paths:
        warn("no T=8 weights; skipping l1_vs_size.png")
        return None
    ecfg = EvalConfig(sizes=cfg.sizes, count_per_size=cfg.count_per_size, seed=cfg.seed)
    rows = evaluate_files(paths, ecfg)
    write_csv(rows, out / "l1_vs_size.csv")
    sizes = sorted({r.size for r in rows})
    fig, ax = plt.subplots(figsize=(7.2, 4.2))
    x = np.arange(len(sizes))
    width = 0.8 / len(paths)
    for k, path in enumerate(paths):
        vals = {r.size: r.l1 for r in rows if r.model == path.stem}
        color = "tab:green" if path.stem.startswith("local") else "tab:purple"
        bars = ax.bar(
            x + (k - (len(paths) - 1) / 2) * width,
            [vals[s] for s in sizes],
            width,
            color=color,
            label=path.stem.replace("-T", ", T="),
        )
        for bar, s in zip(bars, sizes, strict=True):
            if s not in TRAINING_SIZES:
                bar.set_alpha(0.45)
    const = {r.size: r.l1 for r in rows if r.model == CONSTANT}
    ax.plot(x, [const[s] for s in sizes], "k:", marker=".", label="constant predictor")
    trained = [i for i, s in enumerate(sizes) if s in TRAINING_SIZES]
    if trained:
        ax.axvspan(
            trained[0] - 0.5, trained[-1] + 0.5, color="0.85", zorder=0, label="training sizes"
        )
    ax.set_xticks(x, [str(s) for s in sizes])
    ax.set_xlabel("Number of nodes $|\\mathcal{V}|$")
    ax.set_ylabel("loss $\\mathcal{L}_1$ (= MAE / 2)")
    ax.set_yscale("log")
    ax.legend()
    ax.set_title(f"Error against graph size ({cfg.count_per_size} rgg graphs per size)")
    return _save(fig, out / "l1_vs_size.png", cfg.dpi)


def figure_team(cfg: FigureConfig, out: Path) -> Path | None:
    from agent.model import NumpyGNN
    from agent.weights import load_weights

    path = Path(cfg.weights_dir) / "local-T8.l2w"
    if not path.exists():
        warn(f"{path} missing; skipping team8.png")
        return None
    adj, pos = example_team(cfg.team_seed)
    lam2 = float(algebraic_connectivity(adj))
    est = NumpyGNN(load_weights(path)).run_graph(adj)
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.4, 5.4))
    for i, j in zip(*np.nonzero(np.triu(adj)), strict=True):
        ax.plot(*pos[[i, j]].T, color="0.55", lw=1.5, zorder=1)
    ax.scatter(pos[:, 0], pos[:, 1], s=900, color="tab:orange", edgecolor="k", zorder=2)
    for (px, py), e in zip(pos, est, strict=True):
        ax.text(px, py, f"{e:.2f}", ha="center", va="center", fontsize=9, zorder=3)
    ax.set_title(
        f"8 robots, true $\\lambda_2$ = {lam2:.2f}; local estimates (T=8), mean {est.mean():.2f}"
    )
    ax.set_aspect("equal")
    ax.set_xlim(-0.08, 1.08)
    ax.set_ylim(-0.08, 1.08)
    ax.set_xticks([])
    ax.set_yticks([])
    return _save(fig, out / "team8.png", cfg.dpi)


def example_team(seed: int, candidates: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """(adjacency, positions) of an 8-robot rgg team whose robots are well apart on paper."""
    gs = generate(GraphSpec("rgg", (8,), candidates, seed))
    pos = gs.pos[8].astype(np.float64)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1) + 9 * np.eye(8)
    apart = d.min(axis=(1, 2))
    k = int(np.argmax(apart >= 0.15)) if (apart >= 0.15).any() else int(np.argmax(apart))
    return gs.adj[8][k].astype(np.float64), pos[k]


def _save(fig: Any, path: Path, dpi: int) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)
    print(f"wrote {path}")
    return path


def draw_all(cfg: FigureConfig) -> list[Path]:
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    drawn = [f(cfg, out) for f in (figure_l1_vs_epoch, figure_l1_vs_size, figure_team)]
    return [p for p in drawn if p is not None]


def _cmd(ns: argparse.Namespace) -> int:
    draw_all(dataclass_from_args(FigureConfig, ns))
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("figures", help="draw the paper's three figures as PNG files")
    add_dataclass_args(p, FigureConfig)
    p.set_defaults(fn=_cmd)
