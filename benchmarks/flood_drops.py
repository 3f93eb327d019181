"""The flood estimator under dropped states: exact or not, and the rounds until the last robot
stops, on unit-square random teams (the batch form, agent/flood.py `simulate`).

    .venv/bin/python benchmarks/flood_drops.py [--graphs 5] [--sizes 10 25 50]

Per drop probability p and team size, ``--graphs`` seeded rgg-square teams (agent/formations.py),
every state dropped with probability p in every round (the agents' own coin, agent/simulate.py
`Heard`), at most 128 rounds: how many teams end with every robot closed and exact (1e-9), and
each team's rounds until its last robot stopped.
"""

from __future__ import annotations

import argparse

import numpy as np

from agent import flood, formations
from agent.graphs import lambda2
from agent.simulate import Heard


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--graphs", type=int, default=5)
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50])
    p.add_argument("--drops", type=float, nargs="+", default=[0.05, 0.1, 0.2])
    ns = p.parse_args()
    print(f"{'drop':>5} {'robots':>6}  {'exact':>7}  rounds to the last stop")
    for drop in ns.drops:
        for n in ns.sizes:
            exact, rounds = 0, []
            for seed in range(ns.graphs):
                adj, _ = formations.draw("rgg-square", n, np.random.default_rng(seed))
                ids = [f"r{i}" for i in range(n)]
                heard = Heard(tuple(ids), adj, seed=seed, drop_p=drop)
                out = flood.simulate(ids, adj, 128, heard=heard)
                lam = lambda2(adj.astype(np.float64))
                exact += all(
                    o.closed and o.estimate is not None and abs(o.estimate - lam) <= 1e-9
                    for o in out.values()
                )
                rounds.append(max(o.rounds for o in out.values()))
            print(f"{drop:5.2f} {n:>6}  {exact:>3}/{ns.graphs:<3}  {rounds}", flush=True)


if __name__ == "__main__":
    main()
