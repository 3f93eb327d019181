"""The learned controller against the two it is measured by, in batch (agent/closed_loop.py):
goal, connectivity (its teacher) and learned (agent/policy.py) on held-out missions.

    .venv/bin/python benchmarks/policy_batch.py [--policy weights/policy-connectivity.l2w]
        [--sizes 10 20 50] [--seeds 1 2 3] [--kinds spread split march] [--jobs 2]

For every kind (agent/mission.py `generate`, default range 2.5 and speed 0.25), size and
seed (the training used seeds 1001-1002: these are held out), each controller runs
fault-free with ``info="oracle"`` and the flood's lag (``lag="diameter"``) for 2 x (the
farthest goal / the speed + 3 s) of rounds of 0.2 s, as benchmarks/mission_batch.py does.
Per row, over the seeds: the missions connected throughout, the mean fraction of rounds
connected, the least true lambda_2 (unit disk) and weighted lambda_2 (the one the
controllers keep above the floor 0.05), the mean fraction of robots that reached
their goals, the missions where all did and their mean time, the mean ratio of that time to
the goal controller's (where the goal controller stays connected: march), the mean path
length, and the CPU time of the batch loop per robot-round (the whole loop: graph, Senses
and the controller; one process, 2 in parallel).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small eigh calls: threads only cost
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from agent.closed_loop import closed_loop, mission_metrics  # noqa: E402
from agent.control import ControlParams  # noqa: E402
from agent.mission import generate  # noqa: E402
from agent.policy import LearnedController  # noqa: E402

CONTROLLERS = ("goal", "connectivity", "learned")


def one_mission(job: tuple[str, int, int, str]) -> list[dict[str, Any]]:
    """Every controller on one mission: one row each."""
    kind, n, seed, policy = job
    m = generate(kind, n, seed)
    far = float(np.linalg.norm(m.goals - m.starts, axis=1).max())
    rounds = math.ceil(2.0 * (far / m.speed + 3.0) / 0.2)
    rows = []
    for name in CONTROLLERS:
        law: Any = LearnedController(policy, m.radius, m.speed) if name == "learned" else name
        t = time.process_time()
        run = closed_loop(m.starts, m.goals, m.radius, m.speed, law, rounds, 0.2,
                          lag="diameter", seed=seed)  # fmt: skip
        cpu = time.process_time() - t
        mm = mission_metrics(run.positions, m.goals, m.radius, 0.2,
                             ControlParams().goal_tolerance, run.alive)  # fmt: skip
        reached = sum(t is not None for t in mm.robot_goal_times) / n
        rows.append({"kind": kind, "n": n, "seed": seed, "ctrl": name,
                     "connected": mm.connected_fraction, "min_l2": mm.min_lambda2,
                     "min_w": float(run.weighted.min()), "ms": 1e3 * cpu / (rounds * n),
                     "reached": reached, "time": mm.goal_time, "path": mm.mean_path})  # fmt: skip
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of the module docstring."""
    out = ["| kind | robots | controller | connected throughout | rounds connected | "
           "min lambda_2 | min weighted | reached | all reached: time (s) | time / goal's | path "
           "| CPU ms per robot-round |",
           "|---|---:|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]  # fmt: skip
    keys = sorted({(r["kind"], r["n"]) for r in rows}, key=lambda k: (k[0], k[1]))
    for kind, n in keys:
        goal_time = {r["seed"]: r["time"] for r in rows
                     if (r["kind"], r["n"], r["ctrl"]) == (kind, n, "goal")}  # fmt: skip
        for ctrl in CONTROLLERS:
            rs = [r for r in rows if (r["kind"], r["n"], r["ctrl"]) == (kind, n, ctrl)]
            full = [r["time"] for r in rs if r["time"] is not None]
            ratios = [r["time"] / goal_time[r["seed"]] for r in rs
                      if r["time"] is not None and goal_time.get(r["seed"])
                      and kind == "march"]  # fmt: skip
            cell = f"{len(full)}/{len(rs)}" + (f": {statistics.mean(full):.1f}" if full else "")
            out.append(
                f"| {kind} | {n} | {ctrl} | {sum(r['connected'] == 1.0 for r in rs)}/{len(rs)} "
                f"| {statistics.mean(r['connected'] for r in rs):.3f} "
                f"| {min(r['min_l2'] for r in rs):.3f} | {min(r['min_w'] for r in rs):.3f} "
                f"| {statistics.mean(r['reached'] for r in rs):.2f} | {cell} "
                + (f"| {statistics.mean(ratios):.3f} " if ratios else "| - ")
            )
            out[-1] += f"| {statistics.mean(r['path'] for r in rs):.1f} "
            out[-1] += f"| {statistics.mean(r['ms'] for r in rs):.2f} |"
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="weights/policy-connectivity.l2w", help="policy file")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50], help="robots")
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3], help="mission seeds")
    ap.add_argument("--kinds", nargs="+", default=["spread", "split", "march"], help="kinds")
    ap.add_argument("--jobs", type=int, default=2, help="processes")
    ns = ap.parse_args()
    jobs = [(k, n, s, ns.policy) for n in sorted(ns.sizes, reverse=True) for k in ns.kinds
            for s in ns.seeds]  # fmt: skip
    with ProcessPoolExecutor(ns.jobs) as pool:
        rows = [r for rs in pool.map(one_mission, jobs) for r in rs]
    print(table(rows))


if __name__ == "__main__":
    main()
