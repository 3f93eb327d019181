"""Error against bytes: the rounds sweeps' estimators with the bytes each robot sends.

    .venv/bin/python benchmarks/bytes_rounds.py docs/sweeps/rgg10 docs/sweeps/rgg50

For every row of ``DIR/sweep-rounds.csv`` (`python -m trainer sweep --axis rounds`: an
estimator at a number of rounds, its median and 90th-percentile error over the sweep's
graphs) it measures, on the same graphs (the sweep's seed and count, from ``sweep-rounds.json``),
the bytes a robot sends over the whole fault-free run, every message built as the robot builds
it and encoded by agent/wire.py (a run id of 31 characters, as `orchestrator run` makes):

* classical and learned models: the model rounds' states (6 values for the classical
  estimator, 100 for a GNN, plus the hop ball's ids for the general model: the robot's ball
  after t hops), then the agreement (`--agree-rounds`, default): round k's message carries
  the readouts and degrees of the robots within k hops, until the robot's eccentricity + 1,
  then one final message;
* flood (capped at the row's rounds): agent/flood.py's batch form with every message encoded;

(a row already in ``DIR/bytes-rounds.csv`` is kept, not measured again) and adds the rounds
with the agreement ("rounds in all": the model's plus eccentricity + 2, the median over
robots; the flood has no agreement). Writes ``DIR/bytes-rounds.csv`` and
``DIR/bytes-rounds.png`` (median error against the median robot's bytes, log-log, 90th
percentile as a band).
"""

from __future__ import annotations

import argparse
import csv
import functools
import json
from pathlib import Path

import numpy as np

from agent import flood, wire

RUN = "rgg10-20261217-081102-5e0c1a2b"  # the length of a run id orchestrator run makes


def balls(adj: np.ndarray) -> np.ndarray:
    """[n, n + 1] |ball_i(k)|: robots within k hops of robot i, k = 0..n."""
    n = len(adj)
    a = (adj > 0).astype(np.float32)
    reach = np.eye(n, dtype=bool)
    out = [reach.sum(axis=1)]
    for _ in range(n):
        reach = reach | (reach.astype(np.float32) @ a > 0)
        out.append(reach.sum(axis=1))
    return np.stack(out, axis=1)


def _ids(count: int) -> list[str]:
    return [str(i) for i in range(count)]


@functools.cache
def state_bytes(dim: int, ball: int | None) -> int:
    ids = None if ball is None else tuple(_ids(ball))
    return len(wire.encode(wire.State(RUN, "0", 1, np.zeros(dim), ids)))


@functools.cache
def agree_bytes(known: int) -> int:
    values = dict.fromkeys(_ids(known), 0.5)
    return len(wire.encode(wire.Agree(RUN, "0", 20, values, degrees=dict.fromkeys(values, 5))))


def learned_bytes(adj: np.ndarray, steps: int, dim: int, hops: bool) -> tuple[float, float]:
    """(the median robot's bytes, its rounds in all) of a model run plus its agreement."""
    b = balls(adj)
    ecc = (b < len(adj)).sum(axis=1)  # the first k whose ball holds the team
    per, rounds = [], []
    for i in range(len(adj)):
        if hops:
            total = sum(state_bytes(dim, int(b[i, min(t, len(adj))])) for t in range(steps))
        else:
            total = steps * state_bytes(dim, None)
        total += sum(agree_bytes(int(b[i, k])) for k in range(int(ecc[i]) + 1))
        total += agree_bytes(int(b[i, -1]))  # the final message
        per.append(total)
        rounds.append(steps + int(ecc[i]) + 2)
    return float(np.median(per)), float(np.median(rounds))


def flood_bytes(adj: np.ndarray, cap: int) -> tuple[float, float]:
    ids = _ids(len(adj))
    out = flood.simulate(ids, adj, cap, count_bytes=True)
    return float(np.median([o.sent_bytes for o in out.values()])), float(
        np.median([o.rounds for o in out.values()])
    )


def one_dir(d: Path) -> list[dict]:
    from trainer.sizes import SizeConfig, fresh_sets

    meta = json.loads((d / "sweep-rounds.json").read_text())
    size, count, seed = int(meta["size"]), int(meta["count"]), int(meta["seed"])
    gs = fresh_sets(SizeConfig(sizes=(size,), family=(meta["family"],), count_per_size=count,
                               seed=seed))[(meta["family"], size)]  # fmt: skip
    adjs = gs.adj[size]
    with open(d / "sweep-rounds.csv", newline="") as f:
        rows = [r for r in csv.DictReader(f) if r["kind"] == "agreed"]
    old = {}
    if (d / "bytes-rounds.csv").exists():  # rows already measured are kept (a resumed sweep)
        with open(d / "bytes-rounds.csv", newline="") as f:
            old = {(o["estimator"], int(o["rounds"])): o for o in csv.DictReader(f)}
    out = []
    for r in rows:
        est, rounds = r["estimator"], int(r["rounds"])
        if (est, rounds) in old:
            o = old[(est, rounds)]
            out.append({k: o[k] if k == "estimator" else float(o[k]) for k in o})
            out[-1]["rounds"], out[-1]["size"] = rounds, size
            continue
        per, total = [], []
        for adj in adjs:
            if est == "flood":
                b, t = flood_bytes(adj, rounds)
            elif est == "classical":
                b, t = learned_bytes(adj, rounds, 6, False)
            else:
                b, t = learned_bytes(adj, rounds, 100, est.startswith("general"))
            per.append(b)
            total.append(t)
        out.append(
            {
                "estimator": est,
                "rounds": rounds,
                "rounds_in_all": float(np.median(total)),
                "bytes_per_robot": float(np.median(per)),
                "median_rel": float(r["median_rel"]),
                "p90_rel": float(r["p90_rel"]),
                "size": size,
            }
        )
        print(
            f"{d.name} {est:>10} {rounds:>5} rounds ({out[-1]['rounds_in_all']:.0f} in all): "
            f"{out[-1]['bytes_per_robot']:.0f} bytes per robot, agreed median "
            f"{out[-1]['median_rel']:.4f}",
            flush=True,
        )
    with open(d / "bytes-rounds.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(out[0]))
        w.writeheader()
        w.writerows(out)
    return out


def figure(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.5))
    for est in dict.fromkeys(r["estimator"] for r in rows):
        pts = sorted((r for r in rows if r["estimator"] == est), key=lambda r: r["bytes_per_robot"])
        x = [r["bytes_per_robot"] for r in pts]
        med = [max(r["median_rel"], 1e-6) for r in pts]
        p90 = [max(r["p90_rel"], 1e-6) for r in pts]
        ax.plot(x, med, marker="o", label=est)
        if len(pts) > 1:
            ax.fill_between(x, med, p90, alpha=0.15)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("bytes sent per robot over the run (median robot)")
    ax.set_ylabel("agreed relative error (median; band to p90)")
    ax.set_title(f"error against bytes, random geometric teams of {rows[0]['size']}")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dirs", nargs="+", type=Path, help="sweep directories with sweep-rounds.csv")
    ns = p.parse_args()
    for d in ns.dirs:
        figure(one_dir(d), d / "bytes-rounds.png")


if __name__ == "__main__":
    main()
