"""The classical estimator on weighted teams: lambda_2 and each robot's Fiedler component.

Run::

    .venv/bin/python benchmarks/classical_fiedler.py            # 20 graphs per size, ~1 min
    .venv/bin/python benchmarks/classical_fiedler.py --graphs 5

Seeded random geometric teams of 10, 20 and 50 robots (uniform in the unit square, range
0.45 / 0.35 / 0.25, drawn again until connected: agent/graphs.py ``geometric_links``), link
weights w(d) of agent/radio.py ``link_weight``. The batch form (agent/classical.py
``PowerIteration.run_graph(..., fiedler=True)``) runs N rounds; per graph:

* ``lam2``: the median over robots of |e_i - lambda_2| / lambda_2 (lambda_2 of L_w exact,
  agent/graphs.py ``fiedler``);
* ``v``: ||v_est - v|| with v_est the robots' `fiedler` components (sign aligned to v; a
  robot with None counts 0);
* ``dir``: the same for v_est / ||v_est|| (the direction alone: what is left when the
  normalisation z is taken out).

Median / p90 over graphs. ``moving``: the same teams drifting (every robot moves by a normal
step of ``--drift`` per round, a step that would disconnect the team is not taken), 1000
rounds, scored against that round's weighted graph.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent.classical import PowerIteration, start_value  # noqa: E402
from agent.formations import connected  # noqa: E402
from agent.graphs import fiedler, geometric_links  # noqa: E402
from agent.radio import link_lengths, link_weight  # noqa: E402

SIZES = {10: 0.45, 20: 0.35, 50: 0.25}
ROUNDS = (50, 100, 200, 400)
MOVING = (250, 500, 1000)


def weights(pos: np.ndarray, radius: float) -> np.ndarray:
    """The weighted adjacency of robots at ``pos``: w(d) on every link, 0 elsewhere."""
    w = link_weight(link_lengths(pos), radius)
    np.fill_diagonal(w, 0.0)
    return np.asarray(w)


def team(n: int, radius: float, rng: np.random.Generator) -> np.ndarray:
    while True:
        pos = rng.uniform(0.0, 1.0, size=(n, 2))
        if connected(geometric_links(pos, radius)):
            return pos


def drift(pos: np.ndarray, radius: float, step: float, rounds: int, seed: int) -> np.ndarray:
    """[rounds, n, 2]: a random walk of the team that never disconnects it."""
    rng = np.random.default_rng(seed)
    out = [pos]
    for _ in range(rounds - 1):
        new = out[-1] + rng.normal(0.0, step, size=pos.shape)
        out.append(new if connected(geometric_links(new, radius)) else out[-1])
    return np.array(out)


def score(
    algo: PowerIteration,
    w: np.ndarray,
    starts: list[float],
    links_at: Callable[[int], np.ndarray] | None = None,
) -> tuple[float, float, float]:
    """(lam2, v, dir) errors of one run against the last round's graph (module docstring)."""
    truth = w if links_at is None else links_at(algo.steps - 1)
    lam2, v = fiedler(truth)
    est, comp = algo.run_graph(w, starts, links_at=links_at, fiedler=True)
    comp = np.nan_to_num(comp)
    sign = 1.0 if comp @ v >= 0 else -1.0
    norm = np.linalg.norm(comp)
    unit = comp / norm if norm > 0 else comp
    err = float(np.median(np.abs(est - lam2)) / lam2)
    return err, float(np.linalg.norm(sign * comp - v)), float(np.linalg.norm(sign * unit - v))


def cell(rows: list[tuple[float, float, float]]) -> str:
    a = np.array(rows)
    med, p90 = np.median(a, axis=0), np.percentile(a, 90, axis=0)
    return " | ".join(f"{m:.3f} / {p:.3f}" for m, p in zip(med, p90, strict=True))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--graphs", type=int, default=20, help="graphs per team size")
    ap.add_argument("--drift", type=float, default=0.002, help="the moving teams' step per round")
    ap.add_argument("--seed", type=int, default=0, help="the first graph's seed")
    cfg = ap.parse_args()
    print("| n | rounds | lam2 rel. error | v error | dir error |")
    print("|---:|---|---|---|---|")
    for n, radius in SIZES.items():
        graphs = [team(n, radius, np.random.default_rng(cfg.seed + k)) for k in range(cfg.graphs)]
        starts = [[start_value(k, str(i)) for i in range(n)] for k in range(cfg.graphs)]
        for rounds in ROUNDS:
            algo = PowerIteration(rounds, team_size=n)
            rows = [score(algo, weights(p, radius), s) for p, s in zip(graphs, starts, strict=True)]
            print(f"| {n} | {rounds} | {cell(rows)} |", flush=True)
        paths = [
            drift(p, radius, cfg.drift, max(MOVING), cfg.seed + k) for k, p in enumerate(graphs)
        ]
        for rounds in MOVING:
            algo = PowerIteration(rounds, team_size=n)
            rows = []
            for path, s in zip(paths, starts, strict=True):
                at = [weights(p, radius) for p in path[:rounds]]
                rows.append(score(algo, at[0], s, links_at=at.__getitem__))
            print(f"| {n} | moving {rounds} | {cell(rows)} |", flush=True)


if __name__ == "__main__":
    main()
