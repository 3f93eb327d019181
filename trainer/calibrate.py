"""Calibrate a model's error bars: split-conformal residual quantiles, written into its file.

    python -m trainer calibrate weights/general.l2w --out weights/general.l2w
    python -m trainer calibrate weights/local-T8.l2w --out weights/local-T8.l2w --sizes 9 11 \\
        --inside-envelope

On ``--count`` fresh graphs of ``--family`` (default ``mixf``: the training mix and the
robot formations, trainer/data.py; seeds no training or validation set uses) at sizes
``--sizes LO HI``, it runs the model as the robots do (batch form, fault-free) and measures
the residual ln lambda_2 - ln estimate of the agreed estimate (per graph) and of every
robot's own (per robot). Per bucket of what the robots know after the agreement
(agent/interval.py: team size, the spread of the team's degrees, the share of robots of
degree 1 or 2; for a robot's own also whether its hop ball after T rounds is short of the
team) it keeps the split-conformal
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

from trainer.cli import add_dataclass_args, arg, dataclass_from_args
from trainer.data import CACHE_HELP

#: a bucket with fewer samples than this takes its size bin's quantiles
MIN_BUCKET = 40
SIZE_EDGES = (8, 16, 32, 64)
CV_QUANTILES = (0.25, 0.5, 0.75)  # the degree spread's edges, over the calibration graphs
LOW_EDGES = (0.1, 0.5)  # the share of robots of degree 1 or 2
#: the shape cells (agent/interval.py ``shape``): cycle rank per robot (the first bin holds
#: the trees), leaf share; a cell with fewer than SHAPE_MIN calibration graphs is unseen
CYCLE_EDGES = (0.005, 0.1, 0.25, 0.5, 1.0, 2.0)
LEAF_EDGES = (0.05, 0.15, 0.3, 0.5, 0.7, 0.9)
SHAPE_MIN = 3
SEED = 3_000_017  # no training or validation set uses it


@dataclass
class CalibrateConfig:
    """Options of `python -m trainer calibrate` (each is a --flag)."""

    out: str = arg("", "the weights file to write (required; may be the input)")
    family: str = arg("mixf", "calibration family (trainer/data.py)")
    sizes: tuple[int, ...] = arg((4, 100), "LO HI team sizes, every size between drawn uniformly")
    count: int = arg(4000, "calibration graphs")
    level: float = arg(0.9, "the interval is meant to hold lambda_2 this often")
    seed: int = arg(SEED, "seed of the calibration graphs")
    inside_envelope: bool = arg(False, "keep only graphs inside the model's training envelope")
    cache_dir: str = arg("", CACHE_HELP)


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
    """Per graph [n, degree spread, low-degree share, cycle rank per robot, leaf share, agreed
    residual] and per robot [n, spread, share, wide, local residual] (agent/interval.py
    `features`, `shape_features`)."""
    import torch

    from agent.interval import TINY, features, shape_features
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
        a = torch.from_numpy(adj.astype(np.float32))
        with torch.no_grad():
            out, pooled = (x.double() for x in model.readouts(a))
            local = model.to_estimate(out).numpy()
            agreed = model.to_estimate(pooled.mean(dim=1)).numpy()
        if weights.config.uses_hops:
            wide = eccentricities(adj) > steps
        else:
            wide = np.zeros(local.shape, bool)
        ln_lam = np.log(lam)
        for g in range(len(adj)):
            deg = adj[g].sum(axis=1).astype(int)
            cv, low = features(deg)
            cyc, leaf = shape_features(deg)
            graphs.append((n, cv, low, cyc, leaf, ln_lam[g] - np.log(max(agreed[g], TINY))))
            res = ln_lam[g] - np.log(np.maximum(local[g], TINY))
            robots += [(n, cv, low, float(wide[g, i]), res[i]) for i in range(n)]
    return np.array(graphs, dtype=np.float64), np.array(robots, dtype=np.float64), spec


def conformal(res: np.ndarray, level: float) -> tuple[float, float]:
    """The split-conformal (lo, hi) of these residuals at ``level``."""
    m = len(res)
    s = np.sort(res)
    a = (1.0 - level) / 2.0
    k_hi = min(m, int(np.ceil((m + 1) * (1.0 - a))))
    k_lo = max(1, int(np.floor((m + 1) * a)))
    return float(s[k_lo - 1]), float(s[k_hi - 1])


def _quantiles(keys: np.ndarray, res: np.ndarray, shape: tuple[int, ...], level: float,
               fallback: np.ndarray) -> np.ndarray:  # fmt: skip
    """[2, *shape] (lo, hi) per bucket; a bucket with fewer than MIN_BUCKET residuals takes
    ``fallback`` [2, shape[0]] of its size bin."""
    out = np.zeros((2, *shape))
    for index in np.ndindex(*shape):
        pick = np.all(keys == np.array(index), axis=1)
        if pick.sum() >= MIN_BUCKET:
            out[(slice(None), *index)] = conformal(res[pick], level)
        else:
            out[(slice(None), *index)] = fallback[:, index[0]]
    return out


def shape_counts(graphs: np.ndarray) -> dict:
    """The ``shape`` cells of agent/interval.py: calibration graphs per (size, cycle rank per
    robot, leaf share) cell; ``graphs`` as `residuals` returns them."""
    keys = [np.searchsorted(e, graphs[:, c], side="right")
            for c, e in ((0, SIZE_EDGES), (3, CYCLE_EDGES), (4, LEAF_EDGES))]  # fmt: skip
    counts = np.zeros((len(SIZE_EDGES) + 1, len(CYCLE_EDGES) + 1, len(LEAF_EDGES) + 1), int)
    np.add.at(counts, tuple(keys), 1)
    return {
        "cycle_edges": list(CYCLE_EDGES),
        "leaf_edges": list(LEAF_EDGES),
        "counts": counts.tolist(),
        "min_count": SHAPE_MIN,
    }


def calibrate(path: str | Path, cfg: CalibrateConfig):  # noqa: ANN201 - a Calibration
    """The calibration of one model (module docstring)."""
    from agent.interval import Calibration

    t0 = time.time()
    graphs, robots, spec = residuals(path, cfg)
    cv_edges = [float(x) for x in np.quantile(graphs[:, 1], CV_QUANTILES)]
    edges = (SIZE_EDGES, cv_edges, LOW_EDGES)

    def keys(rows: np.ndarray) -> np.ndarray:
        return np.stack(
            [np.searchsorted(e, rows[:, k], side="right") for k, e in enumerate(edges)], axis=1
        )

    shape = tuple(len(e) + 1 for e in edges)
    g_keys, r_keys = keys(graphs), keys(robots)
    everything = conformal(graphs[:, -1], cfg.level)
    by_size = np.array([
        conformal(graphs[g_keys[:, 0] == i, -1], cfg.level)
        if (g_keys[:, 0] == i).sum() >= MIN_BUCKET else everything
        for i in range(shape[0])
    ]).T  # fmt: skip
    r_by_size = np.array([
        conformal(robots[r_keys[:, 0] == i, -1], cfg.level)
        if (r_keys[:, 0] == i).sum() >= MIN_BUCKET else everything
        for i in range(shape[0])
    ]).T  # fmt: skip
    agreed = _quantiles(g_keys, graphs[:, -1], shape, cfg.level, by_size)
    r_full = np.concatenate([r_keys, robots[:, 3:4].astype(int)], axis=1)
    local = _quantiles(r_full, robots[:, -1], (*shape, 2), cfg.level, r_by_size)
    cal = Calibration.from_dict(
        {
            "shape": shape_counts(graphs),
            "level": cfg.level,
            "size_edges": list(SIZE_EDGES),
            "cv_edges": cv_edges,
            "low_edges": list(LOW_EDGES),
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
