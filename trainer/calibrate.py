"""Calibrate a model's error bars: split-conformal residual quantiles, written into its file.

    python -m trainer calibrate weights/general.l2w --out weights/general.l2w
    python -m trainer calibrate weights/local-T8.l2w --out weights/local-T8.l2w --sizes 9 11 \\
        --inside-envelope

On ``--count`` fresh graphs of ``--family`` (default ``mixf``: the training mix and the
robot formations, trainer/data.py; seeds no training or validation set uses) at sizes
``--sizes LO HI``, it runs the model as the robots do (batch form, fault-free) and measures
the residual ln lambda_2 - ln estimate of the agreed estimate (per graph) and of every
robot's own (per robot). Per bucket of what the robots know (agent/interval.py: team size,
and the spread of the readouts the agreement gathers; for a robot's own, team size and
whether its hop ball after T rounds is short of the team) it keeps the split-conformal
quantiles at (1 - level) / 2 and (1 + level) / 2 (the ceil((m + 1) q)-th of the m residuals;
a bucket with fewer than ``MIN_BUCKET`` falls back to its size bin's). The weights file is
written again with that ``interval`` (weights format version 3), tensors unchanged.
``--inside-envelope`` keeps only graphs inside the model's training envelope (what
``--weights auto`` runs the model on).
"""

from __future__ import annotations

import argparse
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from trainer.cli import add_dataclass_args, dataclass_from_args

#: a bucket with fewer samples than this takes its size bin's quantiles
MIN_BUCKET = 40
SIZE_EDGES = (8, 16, 32, 64)
SPREAD_QUANTILES = (0.25, 0.5, 0.75)  # the spread bins' edges, over the calibration graphs
SEED = 3_000_017  # no training or validation set uses it


@dataclass
class CalibrateConfig:
    """Options of `python -m trainer calibrate` (each is a --flag)."""

    out: str = ""  # the weights file to write (required; may be the input)
    family: str = "mixf"  # calibration family (trainer/data.py)
    sizes: tuple[int, ...] = (4, 100)  # LO HI team sizes, every size between drawn uniformly
    count: int = 4000  # calibration graphs
    level: float = 0.9  # the interval is meant to hold lambda_2 this often
    seed: int = SEED
    inside_envelope: bool = False  # keep only graphs inside the model's training envelope
    cache_dir: str = "data/cache"


def eccentricities(adj: np.ndarray) -> np.ndarray:
    """[B, n] hop eccentricity of every robot (breadth-first, batched)."""
    b, n, _ = adj.shape
    a = (adj > 0).astype(np.float32)
    reach = np.eye(n, dtype=bool)[None].repeat(b, axis=0)
    ecc = np.zeros((b, n), dtype=int)
    for d in range(1, n):
        new = reach | (np.matmul(reach.astype(np.float32), a) > 0)
        grew = (new != reach).any(axis=2)
        ecc[grew] = d
        reach = new
        if not grew.any():
            break
    return ecc


def residuals(path: str | Path, cfg: CalibrateConfig):  # noqa: ANN201 - arrays, below
    """Per graph (n, spread, agreed residual) and per robot (n, wide, local residual)."""
    import torch

    from agent.interval import TINY
    from agent.weights import load_weights, range_reasons
    from trainer.data import GraphSpec, load_or_generate
    from trainer.export import model_from_weights

    weights = load_weights(path)
    model = model_from_weights(path)
    lo, hi = cfg.sizes[0], cfg.sizes[-1]
    spec = GraphSpec(cfg.family, tuple(range(lo, hi + 1)), cfg.count, cfg.seed,
                     degree=(0.0, 14.0), aspect=4.0)  # fmt: skip
    gs = load_or_generate(spec, cfg.cache_dir)
    steps = weights.config.steps
    graphs, robots = [], []
    for n in sorted(gs.adj):
        adj, lam = gs.adj[n], gs.lam2[n]
        if cfg.inside_envelope:
            keep = np.array([not range_reasons(a, weights.envelope) for a in adj], dtype=bool)
            adj, lam = adj[keep], lam[keep]
        if not len(adj):
            continue
        with torch.no_grad():
            out, pooled = (
                x.double() for x in model.readouts(torch.from_numpy(adj.astype(np.float32)))
            )
            local = model.to_estimate(out).numpy()
            values = model.to_estimate(pooled).numpy()  # each robot's readout as an estimate
            agreed = model.to_estimate(pooled.mean(dim=1)).numpy()
        logv = np.log(np.maximum(values, TINY))
        spread = logv.std(axis=1)
        wide = (
            eccentricities(adj) > steps if weights.config.uses_hops else np.zeros(local.shape, bool)
        )
        ln_lam = np.log(lam)
        for g in range(len(adj)):
            graphs.append((n, spread[g], ln_lam[g] - np.log(max(agreed[g], TINY))))
            for i in range(n):
                robots.append((n, wide[g, i], ln_lam[g] - np.log(max(local[g, i], TINY))))
    return np.array(graphs, dtype=np.float64), np.array(robots, dtype=np.float64), spec


def conformal(res: np.ndarray, level: float) -> tuple[float, float]:
    """The split-conformal (lo, hi) of these residuals at ``level``."""
    m = len(res)
    s = np.sort(res)
    a = (1.0 - level) / 2.0
    k_hi = min(m, int(np.ceil((m + 1) * (1.0 - a))))
    k_lo = max(1, int(np.floor((m + 1) * a)))
    return float(s[k_lo - 1]), float(s[k_hi - 1])


def calibrate(path: str | Path, cfg: CalibrateConfig):  # noqa: ANN201 - a Calibration
    """The calibration of one model (module docstring)."""
    from agent.interval import Calibration

    t0 = time.time()
    graphs, robots, spec = residuals(path, cfg)
    size_bins = np.searchsorted(SIZE_EDGES, graphs[:, 0], side="right")
    spread_edges = [float(x) for x in np.quantile(graphs[:, 1], SPREAD_QUANTILES)]
    spread_bins = np.searchsorted(spread_edges, graphs[:, 1], side="right")
    robot_bins = np.searchsorted(SIZE_EDGES, robots[:, 0], side="right")
    rows = len(SIZE_EDGES) + 1
    agreed = np.zeros((2, rows, len(spread_edges) + 1))
    local = np.zeros((2, rows, 2))
    everything = conformal(graphs[:, 2], cfg.level)
    for i in range(rows):
        in_size = size_bins == i
        pooled = (
            conformal(graphs[in_size, 2], cfg.level) if in_size.sum() >= MIN_BUCKET else everything
        )
        for j in range(len(spread_edges) + 1):
            pick = in_size & (spread_bins == j)
            agreed[:, i, j] = (
                conformal(graphs[pick, 2], cfg.level) if pick.sum() >= MIN_BUCKET else pooled
            )
        r_size = robot_bins == i
        r_pooled = (
            conformal(robots[r_size, 2], cfg.level) if r_size.sum() >= MIN_BUCKET else everything
        )
        for w in (0, 1):
            pick = r_size & (robots[:, 1] == w)
            local[:, i, w] = (
                conformal(robots[pick, 2], cfg.level) if pick.sum() >= MIN_BUCKET else r_pooled
            )
    cal = Calibration.from_dict(
        {
            "level": cfg.level,
            "size_edges": list(SIZE_EDGES),
            "spread_edges": spread_edges,
            "agreed_lo": agreed[0].tolist(),
            "agreed_hi": agreed[1].tolist(),
            "local_lo": local[0].tolist(),
            "local_hi": local[1].tolist(),
            "calibrated_on": {
                "data": asdict(spec),
                "graphs": len(graphs),
                "robots": len(robots),
                "inside_envelope": cfg.inside_envelope,
                "method": "split-conformal residual quantiles of ln lambda_2 - ln estimate",
            },
        }
    )
    print(f"calibrated on {len(graphs)} graphs, {len(robots)} robots ({time.time() - t0:.0f} s)")
    return cal


def _cmd(ns: argparse.Namespace) -> int:
    from agent.weights import load_weights, write_weights

    cfg = dataclass_from_args(CalibrateConfig, ns)
    if not cfg.out:
        raise SystemExit("error: --out is required (the weights file to write)")
    w = load_weights(ns.weights)
    cal = calibrate(ns.weights, cfg)
    write_weights(cfg.out, w.config, w.tensors, w.provenance, w.envelope, cal)
    print(f"wrote {cfg.out}")
    return 0


def add_parser(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("calibrate", help="calibrate a model's error bars into its file")
    p.add_argument("weights", help="the weights file (.l2w)")
    add_dataclass_args(p, CalibrateConfig)
    p.set_defaults(fn=_cmd)
