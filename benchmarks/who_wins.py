"""Who wins where, per graph: the flood, the general model after T' rounds and the classical
power iteration at matching rounds, with the rounds and bytes each costs (issue 24, point 3).

    .venv/bin/python benchmarks/who_wins.py [--count 12] [--sizes 10 50 100] [--out DIR]

For every family of agent/formations.py (rgg-square, lattice, platoon, line, ring, star,
tree, clusters) and every size, ``--count`` fresh connected graphs (``formations.draw`` with
the rng ``[--seed, n, family index]``, as benchmarks/trust_table.py draws them), fault-free,
and on each graph:

* ``general-T2``, ``-T4``, ``-T8`` and ``general`` (T = 16): the shipped general GRU read
  after T' rounds (weights/general-T<T'>.l2w: readouts refitted on h(T'), `python -m trainer
  head --steps`), the batch form (trainer/export.py's torch model, equal to the agents' numpy
  one); the agreed team estimate and every robot's own;
* ``classical`` at T = 2, 4, 8, 16, 64 and 256 model rounds (agent/classical.py
  `run_graph`, one 256-round run per graph read at each T; x(0) from run seed 0), agreed =
  the mean of the robots' estimates at T, as the agreement computes;
* ``general local`` and ``classical local``: the same runs' robots' own estimates after the
  T model rounds, without the agreement (rounds in all T, bytes of the model rounds alone;
  their error per graph is the median over the robots, in both error columns);
* ``flood`` capped at 2, 4, 8 and 16 rounds and uncapped (agent/flood.py `simulate`, every
  message encoded): a robot's estimate is the lambda_2 of the topology it holds at the cap
  (the whole team's once closed); it has no agreement, so its "agreed" error is the median of
  its robots'.

Per graph: the agreed estimate's relative error |est - lambda_2| / lambda_2 and the median
over the graph's robots of their own; the rounds in all (model rounds + the agreement's
D + 1, D the hop diameter: the round the last robot holds the agreed estimate; the flood's
cap, or uncapped the round its last robot stops), and the median robot's bytes sent over the
whole run, the agreement's messages included (benchmarks/bytes_rounds.py `learned_bytes`:
every message built and encoded by agent/wire.py). Printed and written per (family, size,
estimator, T): the median and 90th percentile over graphs of each error, the median rounds
and bytes. Writes ``OUT/who-wins.csv``, ``OUT/who-wins-rounds.png`` (median agreed error
against rounds in all, one panel per size, every family pooled per graph) and
``OUT/who-wins-bytes.png`` (against bytes per robot); the classical estimator has no
estimate after 2 rounds (counted as 0, 100 % off in the CSV; not drawn). Resumable: the
per-graph rows go to ``OUT/who-wins-graphs.csv`` and a rerun measures only what is missing
(``--steps 2 4 8 16`` after a ``--steps 16`` run adds the T' models).
"""

from __future__ import annotations

import argparse
import csv
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

from bytes_rounds import RUN, balls, learned_bytes, state_bytes  # noqa: E402

from agent import flood, formations  # noqa: E402
from agent.classical import PowerIteration, start_value  # noqa: E402
from agent.graphs import lambda2  # noqa: E402
from trainer.calibrate import eccentricities  # noqa: E402

GENERAL = {2: "general-T2", 4: "general-T4", 8: "general-T8", 16: "general"}
CLASSICAL_T = (2, 4, 8, 16, 64, 256)
FLOOD_CAPS = (2, 4, 8, 16)
FIELDS = (
    "family", "size", "estimator", "T", "graphs", "agreed_median", "agreed_p90",
    "local_median", "local_p90", "rounds_in_all", "bytes_per_robot", "diameter",
)  # fmt: skip


class Model:
    """A weights file's torch model, fault-free: (local [n], agreed) of one graph."""

    def __init__(self, path: Path) -> None:
        from agent.weights import load_weights
        from trainer.export import model_from_weights

        self.weights = load_weights(path)
        self.model = model_from_weights(path)
        self.steps = self.weights.config.steps

    def __call__(self, adj: np.ndarray) -> tuple[np.ndarray, float]:
        import torch

        a = torch.from_numpy(adj[None].astype(np.float32))
        with torch.no_grad():
            out, pooled = (x.double() for x in self.model.readouts(a))
        local = self.model.to_estimate(out).numpy()[0]
        return local, float(self.model.to_estimate(pooled.mean(dim=1)).numpy()[0])


def _at(history: list, c: int) -> float:
    """A robot's estimate after round c (its last one if it stopped earlier; NaN: none)."""
    v = history[min(c, len(history)) - 1] if history else None
    return float("nan") if v is None else float(v)


def flood_run(ids: list[str], adj: np.ndarray) -> tuple[dict[str, list[int]], dict]:
    """The flood's batch form to its own stop, with each robot's message sizes by round
    (agent/wire.py, the run id as long as `orchestrator run` makes it)."""
    sent: dict[str, list[int]] = {r: [] for r in ids}
    real = flood.encode

    def encode(m):  # noqa: ANN001, ANN202 - wire.Flood -> bytes
        b = real(replace(m, run=RUN))
        sent[m.sender].append(len(b))
        return b

    flood.encode = encode
    try:
        out = flood.simulate(ids, adj, 4 * len(ids) + 8, count_bytes=True)
    finally:
        flood.encode = real
    return sent, out


def one_graph(adj: np.ndarray, models: dict[int, Model], have: set) -> list[dict]:
    """The rows of one graph (estimator, T, agreed error, local error, rounds in all, bytes)
    that ``have`` ((estimator, T) pairs already measured) lacks."""
    n = len(adj)
    lam = lambda2(adj.astype(np.float64))
    ecc = eccentricities(adj[None])[0]
    d = int(ecc.max())
    rows = []

    def rel(x: np.ndarray | float) -> np.ndarray:
        return np.abs(np.asarray(x, dtype=np.float64) - lam) / lam

    for t, m in models.items():
        if ("general", t) in have and ("general local", t) in have:
            continue
        local, agreed = m(adj)
        b, _ = learned_bytes(adj, t, 100, True)
        own = float(np.median(rel(local)))
        rows.append(("general", t, float(rel(agreed)), own, t + d + 1, b))
        rows.append(("general local", t, own, own, t, model_bytes(adj, t, 100, True)))
    if not all((e, t) in have for t in CLASSICAL_T for e in ("classical", "classical local")):
        algo = PowerIteration(max(CLASSICAL_T))
        algo.team_size = n
        _, hist = algo.run_graph(adj, [start_value(0, str(i)) for i in range(n)], history=True)
        for t in CLASSICAL_T:
            est = np.nan_to_num(hist[t - 1])
            b, _ = learned_bytes(adj, t, 6, False)
            own = float(np.median(rel(est)))
            rows.append(("classical", t, float(rel(est.mean())), own, t + d + 1, b))
            rows.append(("classical local", t, own, own, t, model_bytes(adj, t, 6, False)))
    if not all(("flood", c) in have for c in (*FLOOD_CAPS, 0)):
        ids = [str(i) for i in range(n)]
        sent, out = flood_run(ids, adj)
        stop = max(len(v) for v in sent.values())  # the last round any robot sends in
        for cap in (*FLOOD_CAPS, 0):
            # a run capped at c rounds: the first c messages and the estimate after round c
            c = min(cap or stop, stop)
            b = float(np.median([sum(sent[r][:c]) for r in ids]))
            est = np.array([_at(out[r].estimates, c) for r in ids], dtype=np.float64)
            err = float(np.median(np.where(np.isnan(est), 1.0, rel(np.nan_to_num(est)))))
            rows.append(("flood", cap, err, err, c, b))
    keys = ("estimator", "T", "agreed", "local", "rounds", "bytes")
    return [dict(zip(keys, r, strict=True)) | {"diameter": d} for r in rows
            if (r[0], r[1]) not in have]  # fmt: skip


def model_bytes(adj: np.ndarray, steps: int, dim: int, hops: bool) -> float:
    """The median robot's bytes of the model rounds alone (its own estimate, no agreement)."""
    if not hops:
        return float(steps * state_bytes(dim, None))
    b = balls(adj)
    n = len(adj)
    return float(np.median([sum(state_bytes(dim, int(b[i, min(t, n)])) for t in range(steps))
                            for i in range(n)]))  # fmt: skip


ESTIMATORS = ("general", "general local", "classical", "classical local", "flood")


def order(key: tuple[str, int]) -> tuple[int, int]:
    return (ESTIMATORS.index(key[0]), key[1] or 10**6)


def summarise(fam: str, n: int, graphs: list[dict]) -> list[dict]:
    """Per (estimator, T): median and 90th percentile over the graphs."""
    out = []
    for key in sorted({(g["estimator"], int(g["T"])) for g in graphs}, key=order):
        col = [g for g in graphs if (g["estimator"], int(g["T"])) == key]

        def q(name: str, p: float = 50, col: list[dict] = col) -> float:
            return float(np.percentile([float(c[name]) for c in col], p))

        out.append(
            {
                "family": fam, "size": n, "estimator": key[0], "T": key[1],
                "graphs": len(col), "agreed_median": q("agreed"), "agreed_p90": q("agreed", 90),
                "local_median": q("local"), "local_p90": q("local", 90),
                "rounds_in_all": q("rounds"), "bytes_per_robot": q("bytes"),
                "diameter": q("diameter"),
            }
        )  # fmt: skip
    return out


def label(r: dict) -> str:
    t = int(r["T"])
    if r["estimator"] == "flood":
        return f"flood cap {t}" if t else "flood (to its stop)"
    return f"{r['estimator']} T={t}"


def figures(graphs: list[dict], out: Path) -> None:
    """Median agreed error over every graph of a size (all families pooled, per graph)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sizes = sorted({int(g["size"]) for g in graphs})
    for axis, key, name in (("rounds", "rounds", "rounds in all (agreement included)"),
                            ("bytes", "bytes", "bytes sent per robot (median robot)")):  # fmt: skip
        fig, axes = plt.subplots(1, len(sizes), figsize=(5 * len(sizes), 4.2), sharey=True)
        for ax, n in zip(np.atleast_1d(axes), sizes, strict=True):
            gs = [g for g in graphs if int(g["size"]) == n]
            for est, style, color in (("general", "o-", "C0"), ("general local", "o--", "C0"),
                                      ("classical", "s-", "C1"), ("classical local", "s--", "C1"),
                                      ("flood", "^-", "C2")):  # fmt: skip
                # classical T = 2: no estimate yet (counted as 0, 100 % off): not drawn
                ts = sorted({int(g["T"]) for g in gs if g["estimator"] == est
                             and not (est.startswith("classical") and int(g["T"]) < 4)},
                            key=lambda t: t or 10**6)  # fmt: skip
                xs, med, p90 = [], [], []
                for t in ts:
                    col = [g for g in gs if g["estimator"] == est and int(g["T"]) == t]
                    xs.append(float(np.median([float(g[key]) for g in col])))
                    errs = [float(g["agreed"]) for g in col]
                    med.append(max(float(np.median(errs)), 1e-6))
                    p90.append(max(float(np.percentile(errs, 90)), 1e-6))
                label = est if " " in est or est == "flood" else f"{est} agreed"
                ax.plot(xs, med, style, color=color, label=label.replace("local", "own"))
                if " " not in est:
                    ax.fill_between(xs, med, p90, color=color, alpha=0.12)
                for x, y, t in zip(xs, med, ts, strict=True):
                    ax.annotate(str(t) if t else "stop", (x, y), fontsize=7,
                                textcoords="offset points", xytext=(3, 3))  # fmt: skip
            graphs_n = len({(g["family"], g["graph"]) for g in gs})
            fams = len({g["family"] for g in gs})
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel(name)
            ax.set_title(f"{n} robots, {graphs_n} graphs ({fams} families)")
            ax.grid(True, which="both", alpha=0.3)
        np.atleast_1d(axes)[0].set_ylabel("relative error per graph (median; band to p90)")
        np.atleast_1d(axes)[-1].legend(fontsize=8)
        fig.suptitle("agreed: the team estimate; own: a graph's median robot, without the "
                     "agreement; labels: model rounds T (flood: its cap); errors below 1e-6 "
                     "drawn at 1e-6",
                     fontsize=9)  # fmt: skip
        fig.tight_layout()
        fig.savefig(out / f"who-wins-{axis}.png", dpi=110)
        plt.close(fig)


GRAPH_FIELDS = ("family", "size", "graph", "estimator", "T", "agreed", "local", "rounds",
                "bytes", "diameter")  # fmt: skip


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--count", type=int, default=12, help="graphs per family and size")
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 50, 100])
    p.add_argument("--families", nargs="+", default=list(formations.FAMILIES))
    p.add_argument("--seed", type=int, default=2026)
    p.add_argument("--steps", type=int, nargs="+", default=list(GENERAL), help="the T' to run")
    p.add_argument("--out", type=Path, default=REPO / "docs" / "sweeps" / "who-wins")
    ns = p.parse_args()
    models = {t: Model(REPO / "weights" / f"{GENERAL[t]}.l2w") for t in ns.steps}
    for t, m in models.items():
        if m.steps != t:
            raise SystemExit(f"error: {GENERAL[t]}.l2w runs {m.steps} rounds, not {t}")
    ns.out.mkdir(parents=True, exist_ok=True)
    per_path = ns.out / "who-wins-graphs.csv"
    graphs: list[dict] = []
    if per_path.exists():  # resume: what is there is kept, only what it lacks is measured
        with open(per_path, newline="") as f:
            graphs = list(csv.DictReader(f))
    rows: list[dict] = []
    print(
        f"{'family':>10} {'n':>4} {'estimator':>20} {'agreed med':>10} {'p90':>7} "
        f"{'local med':>9} {'p90':>7} {'rounds':>6} {'bytes/robot':>11}",
        flush=True,
    )
    for fam in ns.families:
        for n in ns.sizes:
            t0 = time.time()
            rng = np.random.default_rng([ns.seed, n, formations.FAMILIES.index(fam)])
            for k in range(ns.count):
                adj = formations.draw(fam, n, rng)[0]
                this = (fam, n, k)
                have = {(g["estimator"], int(g["T"])) for g in graphs
                        if (g["family"], int(g["size"]), int(g["graph"])) == this}  # fmt: skip
                for r in one_graph(adj, models, have):
                    graphs.append({"family": fam, "size": n, "graph": k} | r)
            with open(per_path, "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=GRAPH_FIELDS)
                w.writeheader()
                w.writerows(graphs)
            mine = [g for g in graphs if (g["family"], int(g["size"])) == (fam, n)
                    and int(g["graph"]) < ns.count]  # fmt: skip
            for r in summarise(fam, n, mine):
                rows.append(r)
                print(
                    f"{fam:>10} {n:>4} {label(r):>20} {100 * r['agreed_median']:9.1f}% "
                    f"{100 * r['agreed_p90']:6.1f}% {100 * r['local_median']:8.1f}% "
                    f"{100 * r['local_p90']:6.1f}% {r['rounds_in_all']:6.0f} "
                    f"{r['bytes_per_robot']:11.0f}",
                    flush=True,
                )
            print(f"# {fam} {n}: {time.time() - t0:.0f} s", file=sys.stderr, flush=True)
            with open(ns.out / "who-wins.csv", "w", newline="") as f:
                w = csv.DictWriter(f, fieldnames=FIELDS)
                w.writeheader()
                w.writerows(rows)
    mine = [g for g in graphs if int(g["graph"]) < ns.count and int(g["size"]) in ns.sizes
            and g["family"] in ns.families]  # fmt: skip
    print("\nevery family pooled, per graph (median / 90th percentile over graphs):")
    for n in ns.sizes:
        for r in summarise("all", n, [g for g in mine if int(g["size"]) == n]):
            print(
                f"{n:>4} {label(r):>20}  agreed {100 * r['agreed_median']:6.1f}% / "
                f"{100 * r['agreed_p90']:6.1f}%  local {100 * r['local_median']:6.1f}% / "
                f"{100 * r['local_p90']:6.1f}%  {r['rounds_in_all']:4.0f} rounds "
                f"{r['bytes_per_robot']:7.0f} bytes"
            )
    figures(mine, ns.out)
    print(f"wrote {ns.out}/who-wins.csv, who-wins-graphs.csv, who-wins-rounds.png, -bytes.png")


if __name__ == "__main__":
    main()
