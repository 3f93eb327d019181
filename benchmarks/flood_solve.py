"""The flood estimator's local solve at 100-1,000 robots: dense eigvalsh against a numpy
Lanczos, time and error, and what a robot's whole database costs in memory.

    .venv/bin/python benchmarks/flood_solve.py [--sizes 100 250 1000] [--repeat 5]

Per size, one unit-square random geometric team (agent/formations.py ``rgg-square``, seed
``--seed``): the Laplacian lambda_2 by ``numpy.linalg.eigvalsh`` on the dense matrix (what
agent/flood.py does) and by a Lanczos iteration on the sparse Laplacian (edge lists, numpy
only, full reorthogonalisation, deflated against the all-ones vector, stopped when lambda_2
moves less than 1e-12 relative), each timed best-of ``--repeat``; the Lanczos error against
the dense value; the dense matrix's bytes; and, with tracemalloc, the memory of a
`LinkState` holding every robot's record, and the time of its closure check and solve
(`LinkState._update`).
"""

from __future__ import annotations

import argparse
import time
import tracemalloc

import numpy as np

from agent import flood, formations
from agent.graphs import laplacian_lambda2
from agent.wire import Record


def lanczos_lambda2(n: int, u: np.ndarray, v: np.ndarray, tol: float = 1e-12) -> tuple[float, int]:
    """lambda_2 of the Laplacian of the graph with edges (u, v): Lanczos on L restricted to
    the complement of the all-ones vector; returns (value, iterations)."""
    deg = np.bincount(u, minlength=n) + np.bincount(v, minlength=n)

    def lap(x: np.ndarray) -> np.ndarray:
        return deg * x - np.bincount(u, x[v], n) - np.bincount(v, x[u], n)

    rng = np.random.default_rng(0)
    q = rng.standard_normal(n)
    q -= q.mean()
    q /= np.linalg.norm(q)
    basis = [q]
    alphas: list[float] = []
    betas: list[float] = []
    prev = np.inf
    for k in range(n - 1):
        w = lap(basis[-1])
        alphas.append(float(basis[-1] @ w))
        qs = np.array(basis)
        w -= qs.T @ (qs @ w)  # full reorthogonalisation
        w -= qs.T @ (qs @ w)
        w -= w.mean()
        beta = float(np.linalg.norm(w))
        t = np.diag(alphas) + np.diag(betas, 1) + np.diag(betas, -1)
        value = float(np.linalg.eigvalsh(t)[0])
        if abs(value - prev) <= tol * abs(value) or beta < 1e-14:
            return value, k + 1
        prev = value
        betas.append(beta)
        basis.append(w / beta)
    return prev, n - 1


def best(fn: object, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()  # type: ignore[operator]
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[100, 250, 1000])
    p.add_argument("--repeat", type=int, default=5)
    p.add_argument("--seed", type=int, default=7)
    ns = p.parse_args()
    print(
        f"{'robots':>6} {'links':>6}  {'dense ms':>8} {'lanczos ms':>10} {'iters':>5} "
        f"{'lanczos err':>11}  {'matrix MB':>9} {'db MB':>6} {'update ms':>9}",
        flush=True,
    )
    for n in ns.sizes:
        adj, _ = formations.draw("rgg-square", n, np.random.default_rng([ns.seed, n]))
        u, v = np.nonzero(np.triu(adj))
        ids = [f"r{i}" for i in range(n)]
        links = [(ids[a], ids[b]) for a, b in zip(u, v, strict=True)]
        dense = laplacian_lambda2(ids, links)
        t_dense = best(lambda: laplacian_lambda2(ids, links), ns.repeat)  # noqa: B023
        value, iters = lanczos_lambda2(n, u, v)
        t_lanczos = best(lambda: lanczos_lambda2(n, u, v), ns.repeat)  # noqa: B023
        tracemalloc.start()
        state = flood.LinkState(ids[0], [ids[j] for j in np.nonzero(adj[0])[0]])
        for i in range(1, n):
            state._accept(Record(ids[i], 0, frozenset(ids[j] for j in np.nonzero(adj[i])[0])))
        db_mb = tracemalloc.get_traced_memory()[0] / 2**20
        tracemalloc.stop()
        state._solved = None
        t_update = best(lambda: (setattr(state, "_solved", None), state._update(0)), ns.repeat)  # noqa: B023
        assert state.closed and abs(state.estimate - dense) < 1e-12  # type: ignore[operator]
        print(
            f"{n:>6} {len(links):>6}  {1e3 * t_dense:8.2f} {1e3 * t_lanczos:10.2f} {iters:>5} "
            f"{abs(value - dense):11.1e}  {8 * n * n / 2**20:9.1f} {db_mb:6.2f} "
            f"{1e3 * t_update:9.2f}",
            flush=True,
        )


if __name__ == "__main__":
    main()
