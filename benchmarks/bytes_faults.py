"""Bytes against faults: the fault sweeps' estimators with the bytes each robot sends.

    .venv/bin/python benchmarks/bytes_faults.py docs/sweeps/rgg10 [--axes drop kill stall]
    .venv/bin/python benchmarks/bytes_faults.py docs/sweeps/rgg50 --axes drop

For every cell of ``DIR/sweep-<axis>.csv`` (`python -m trainer sweep --axis drop|kill|stall`:
an estimator at a fault value, its agreed error over the sweep's graphs) it measures, on the
same graphs with the same faults (the sweep's options from ``sweep-<axis>.json``; faults
from trainer/sweep.py `cell_faults`, so the same drop coins, kills and stalls), the bytes the
median robot sends over the whole run (benchmarks/bytes_rounds.py: every message built and
encoded as the robots build it):

* flood: agent/flood.py's batch form under the cell's faults with every message encoded (its
  go-back-N resends what a drop lost, so its bytes grow with the faults);
* learned (``--weights auto``'s pick per graph, agent/weights.py `choose_auto`), local-T8 and
  classical (the sweep's ``--classical-rounds``): the fault-free count (a robot sends its state
  every round whatever its neighbours hear, and the agreement's messages as without faults;
  a killed robot's unsent messages are not subtracted, so at a kill this is an upper bound);
* constant: nothing.

Writes ``DIR/bytes-<axis>.csv`` (axis, value, estimator, bytes per robot, the sweep's agreed
median and 90th percentile) and ``DIR/bytes-<axis>.png`` (bytes per robot against the fault
value; agreed median error against bytes per robot).
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "benchmarks"))

from bytes_rounds import learned_bytes  # noqa: E402

from agent import flood  # noqa: E402
from agent.config import FLOOD_ROUNDS  # noqa: E402
from agent.weights import choose_auto, load_weights  # noqa: E402
from trainer.calibrate import eccentricities  # noqa: E402
from trainer.sweep import Cell, SweepConfig, _heard, cell_faults, fresh_graphs, repo_path  # noqa: E402

FIELDS = ("axis", "value", "estimator", "bytes_per_robot", "median_rel", "p90_rel", "size")


def flood_bytes(adj: np.ndarray, ids: tuple[str, ...], seed: int, faults: dict) -> float:
    """The median surviving robot's bytes of the flood under ``faults``, as the sweep runs it
    (trainer/sweep.py `flood_estimator`: faults at the middle of its fault-free run)."""
    own = int(eccentricities(adj[None])[0].max()) + 2
    heard = _heard(adj, ids, seed, faults, own)
    killed = {r: own // 2 for r in faults.get("killed", ())}
    out = flood.simulate(list(ids), adj, FLOOD_ROUNDS, heard, killed, count_bytes=True)
    return float(np.median([o.sent_bytes for o in out.values()]))


def one_axis(d: Path, axis: str) -> list[dict]:
    meta = json.loads((d / f"sweep-{axis}.json").read_text())
    meta = {k: tuple(v) if isinstance(v, list) else v for k, v in meta.items()}
    cfg = SweepConfig(**meta)
    adjs, lam2 = fresh_graphs(cfg, cfg.size, {})
    ids = tuple(str(i) for i in range(cfg.size))
    paper, general = load_weights(repo_path(cfg.paper)), load_weights(repo_path(cfg.weights))
    fault_free: dict[tuple[str, int], float] = {}  # (estimator, graph) -> bytes
    with open(d / f"sweep-{axis}.csv", newline="") as f:
        rows = [
            r for r in csv.DictReader(f) if r["kind"] == "agreed" or r["estimator"] == "constant"
        ]
    out = []
    for r in rows:
        est, value = r["estimator"], float(r["value"])
        per = []
        for g, adj in enumerate(adjs):
            seed = cfg.run_seed + g
            if est == "flood":
                faults, _ = cell_faults(cfg, Cell(value, est, 0, cfg.size), adj, ids, seed,
                                        float(lam2[g]))  # fmt: skip
                per.append(flood_bytes(adj, ids, seed, faults))
                continue
            if est == "constant":
                per.append(0.0)
                continue
            if (est, g) not in fault_free:
                if est == "classical":
                    steps, hops = cfg.classical_rounds, False
                elif est == "local-T8" or choose_auto(paper, general, adj)[0] == "paper":
                    steps, hops = paper.config.steps, False
                else:
                    steps, hops = general.config.steps, True
                fault_free[(est, g)] = learned_bytes(adj, steps, 6 if est == "classical" else 100,
                                                     hops)[0]  # fmt: skip
            per.append(fault_free[(est, g)])
        out.append({"axis": axis, "value": value, "estimator": est,
                    "bytes_per_robot": float(np.median(per)),
                    "median_rel": float(r["median_rel"]), "p90_rel": float(r["p90_rel"]),
                    "size": cfg.size})  # fmt: skip
        print(
            f"{d.name} {axis} {value:g} {est:>10}: {out[-1]['bytes_per_robot']:8.0f} bytes per "
            f"robot, agreed median {out[-1]['median_rel']:.4f}",
            flush=True,
        )
    with open(d / f"bytes-{axis}.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=FIELDS)
        w.writeheader()
        w.writerows(out)
    return out


def figure(rows: list[dict], axis: str, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for est in dict.fromkeys(r["estimator"] for r in rows):
        if est == "constant":
            continue
        pts = sorted((r for r in rows if r["estimator"] == est), key=lambda r: r["value"])
        x = [r["value"] for r in pts]
        b = [r["bytes_per_robot"] for r in pts]
        med = [max(r["median_rel"], 1e-6) for r in pts]
        (line,) = left.plot(x, b, "o-", label=est)
        right.plot(b, med, "o-", color=line.get_color(), label=est)
    left.set_yscale("log")
    left.set_xlabel({"drop": "drop probability", "kill": "fraction of robots killed",
                     "stall": "rounds a stalled robot misses"}[axis])  # fmt: skip
    left.set_ylabel("bytes sent per robot over the run (median robot)")
    right.set_xscale("log")
    right.set_yscale("log")
    right.set_xlabel("bytes sent per robot")
    right.set_ylabel("agreed relative error (median)")
    for ax in (left, right):
        ax.grid(True, which="both", alpha=0.3)
    right.legend(fontsize=8)
    fig.suptitle(f"{axis} sweep, {rows[0]['size']} robots: bytes per robot (errors below 1e-6 "
                 "drawn at 1e-6)", fontsize=10)  # fmt: skip
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dir", type=Path, help="a sweep directory with sweep-<axis>.csv")
    p.add_argument("--axes", nargs="+", default=["drop", "kill", "stall"])
    ns = p.parse_args()
    for axis in ns.axes:
        figure(one_axis(ns.dir, axis), axis, ns.dir / f"bytes-{axis}.png")


if __name__ == "__main__":
    main()
