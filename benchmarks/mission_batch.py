"""Robots that act, in batch (agent/closed_loop.py): the goal controller against the
connectivity controller on generated missions, and the defaults of agent/control.py
`ControlParams` checked against issue 28's goals (docs/mission.md has the table).

    .venv/bin/python benchmarks/mission_batch.py [--sizes 10 20 50] [--seeds 1 2 3 4 5]
        [--kinds spread split march] [--period 0.2] [--jobs 2] [--figures docs/figures]

For every kind (``spread``, ``split``, ``march``: agent/mission.py `generate`, default range
and speed), size and seed, both controllers run with ``info="oracle"`` and the flood's lag (D
+ 1 rounds, D the hop diameter of the robot's component that round: ``lag="diameter"``) for
2 x (the farthest goal / the speed + 3 s) of rounds of ``--period``, in three conditions:

- ``none``: fault-free;
- ``kill``: one robot killed at the middle of the goal controller's time to its goals (a
  quarter of the run where it never gets there): a cut vertex of that controller's graph at
  that round (the one leaving the most even split), else the robot of the highest degree;
- ``drop``: each message lost with probability 5 %.

Per row (over the seeds): the missions that stayed connected throughout, the mean fraction
of rounds connected, the least true lambda_2 (unit disk) and the least weighted one, the
missions whose robots all reached their goals and their mean time, the mean and worst ratio
of that time to the goal controller's fault-free time (only where the goal controller stays
connected, march), the mean path length and, for ``kill``, how many victims were cut
vertices, how many kills cut the team and the most rounds it then took to reconnect
(``never``: not by the end). ``rho``: the fastest fall of the weighted lambda_2 per second
under the goal controller while connected (agent/control.py, the margin rule). ``--figures``
writes mission_lambda2.png and mission_paths.png (the spread mission of the middle size,
seed 1).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # small eigh calls: threads only cost
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import math  # noqa: E402
import statistics  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from agent.closed_loop import ClosedLoop, closed_loop, mission_metrics  # noqa: E402
from agent.control import ControlParams  # noqa: E402
from agent.formations import connected  # noqa: E402
from agent.graphs import geometric_links  # noqa: E402
from agent.mission import Mission, generate  # noqa: E402

CONTROLLERS = ("goal", "connectivity")
CONDITIONS = ("none", "kill", "drop")
DROP = 0.05


def run_length(m: Mission, period_s: float) -> int:
    far = float(np.linalg.norm(m.goals - m.starts, axis=1).max())
    return math.ceil(2.0 * (far / m.speed + 3.0) / period_s)


def victim(run: ClosedLoop, r: int, radius: float) -> tuple[int, bool]:
    """The robot to kill at round r: the cut vertex leaving the most even split, else the
    robot of the highest degree; and whether it is a cut vertex."""
    adj = geometric_links(run.positions[r], radius)
    best, score = -1, 0
    for k in range(len(adj)):
        keep = np.flatnonzero(np.arange(len(adj)) != k)
        if connected(adj[np.ix_(keep, keep)]):
            continue
        sizes = _component_sizes(adj[np.ix_(keep, keep)])
        if min(sizes) > score:
            best, score = k, min(sizes)
    if best >= 0:
        return best, True
    return int(adj.sum(axis=1).argmax()), False


def _component_sizes(adj: np.ndarray) -> list[int]:
    seen = np.zeros(len(adj), dtype=bool)
    sizes = []
    for s in range(len(adj)):
        if seen[s]:
            continue
        comp = np.zeros(len(adj), dtype=bool)
        comp[s] = True
        frontier = comp.copy()
        while frontier.any():
            frontier = adj[frontier].any(axis=0) & ~comp
            comp |= frontier
        seen |= comp
        sizes.append(int(comp.sum()))
    return sizes


def measure(run: ClosedLoop, m: Mission, period_s: float, kill_round: int | None) -> dict:
    params = ControlParams()
    mm = mission_metrics(run.positions, m.goals, m.radius, period_s, params.goal_tolerance,
                         run.alive)  # fmt: skip
    row: dict[str, Any] = {"connected": mm.connected_fraction, "min_l2": mm.min_lambda2,
                           "min_w": float(run.weighted.min()),
                           "time": mm.goal_time, "path": mm.mean_path}  # fmt: skip
    if kill_round is not None:
        down = run.lambda2[kill_round:] == 0.0
        row["cut"] = bool(down.any())
        if down.any():
            first = int(np.argmax(down))
            back = np.flatnonzero(~down[first:])
            row["reconnect"] = int(first + back[0]) if len(back) else None
    return row


def one_mission(job: tuple[str, int, int, float]) -> dict:
    """Every controller and condition on one mission."""
    kind, n, seed, period_s = job
    m = generate(kind, n, seed)
    rounds = run_length(m, period_s)
    base = {"kind": kind, "n": n, "seed": seed}
    out: dict[str, Any] = {"key": (kind, n, seed), "rows": []}
    common = dict(radius=m.radius, speed=m.speed, rounds=rounds, period_s=period_s,
                  lag="diameter", seed=seed)  # fmt: skip
    free = {c: closed_loop(m.starts, m.goals, kind=c, **common) for c in CONTROLLERS}  # type: ignore[arg-type]
    goal_time = measure(free["goal"], m, period_s, None)["time"]
    w = free["goal"].weighted
    ok = (w[:-1] > 0) & (w[1:] > 0)
    out["rho"] = float(np.max(np.where(ok, w[:-1] - w[1:], 0.0)) / period_s)
    kill_at = round(goal_time / period_s / 2) if goal_time is not None else rounds // 4
    for c in CONTROLLERS:
        row = measure(free[c], m, period_s, None)
        out["rows"].append({**base, "ctl": c, "cond": "none", "goal_time": goal_time, **row})
        k, is_cut = victim(free[c], kill_at, m.radius)
        run = closed_loop(m.starts, m.goals, kind=c, kill={k: kill_at}, **common)  # type: ignore[arg-type]
        row = measure(run, m, period_s, kill_at)
        out["rows"].append({**base, "ctl": c, "cond": "kill", "goal_time": goal_time,
                            "is_cut": is_cut, **row})  # fmt: skip
        run = closed_loop(m.starts, m.goals, kind=c, drop=DROP, **common)  # type: ignore[arg-type]
        row = measure(run, m, period_s, None)
        out["rows"].append({**base, "ctl": c, "cond": "drop", "goal_time": goal_time, **row})
    if kind == "spread" and seed == 1:
        out["figure"] = (m, free["goal"], free["connectivity"])
    return out


def _fmt(x: float | None, spec: str = ".2f") -> str:
    return "-" if x is None else format(x, spec)


def table_row(rows: list[dict]) -> str:
    """One line over the seeds of a (kind, size, condition, controller)."""
    r0 = rows[0]
    stayed = sum(r["connected"] == 1.0 for r in rows)
    reached = [r["time"] for r in rows if r["time"] is not None]
    timed = [r for r in rows if r["time"] is not None and r["goal_time"] is not None]
    ratios = [r["time"] / r["goal_time"] for r in timed if r["kind"] == "march"]
    cell = (
        f"{len(reached)}/{len(rows)} {_fmt(statistics.mean(reached) if reached else None, '.1f')}"
    )
    mean, worst = (statistics.mean(ratios), max(ratios)) if ratios else (None, None)
    ratio = f"{_fmt(mean)}/{_fmt(worst)}"
    recon = "-"
    if r0["cond"] == "kill":
        cuts = [r for r in rows if r.get("cut")]
        backs = [r.get("reconnect") for r in cuts]
        worst = "never" if any(b is None for b in backs) else str(max(backs, default=0))
        victims = sum(bool(r.get("is_cut")) for r in rows)
        recon = f"{victims}/{len(rows)}, {len(cuts)}/{len(rows)} {worst if cuts else '-'}"
    return (
        f"| {r0['kind']} | {r0['n']} | {r0['cond']} | {r0['ctl']} | {stayed}/{len(rows)} | "
        f"{statistics.mean(r['connected'] for r in rows):.3f} | "
        f"{min(r['min_l2'] for r in rows):.3f} | {min(r['min_w'] for r in rows):.4f} | "
        f"{cell} | {ratio} | "
        f"{statistics.mean(r['path'] for r in rows):.1f} | {recon} |"
    )


def figures(m: Mission, goal: ClosedLoop, conn: ClosedLoop, folder: Path) -> list[Path]:
    """lambda_2(t) of both controllers, and both teams' paths (start, goal, path)."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return []
    folder.mkdir(parents=True, exist_ok=True)
    t = np.arange(goal.rounds) * goal.period_s
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for run, name in ((goal, "goal"), (conn, "connectivity")):
        ax.plot(t, run.weighted, label=f"{name}: weighted lambda_2")
        ax.plot(t, run.lambda2, ls=":", label=f"{name}: lambda_2 (unit disk)")
    p = ControlParams()
    ax.axhline(p.threshold, color="grey", lw=0.8, ls="--", label="threshold lambda*")
    ax.axhline(p.floor, color="red", lw=0.8, ls="--", label="floor eps")
    ax.set(xlabel="t (s)", ylabel="lambda_2 (symlog)", title=f"{m.name}: true lambda_2")
    ax.set_yscale("symlog", linthresh=0.01)
    ax.set_ylim(bottom=0.0)
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    paths = [folder / "mission_lambda2.png", folder / "mission_paths.png"]
    fig.savefig(paths[0], dpi=120)
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.5), sharex=True, sharey=True)
    for ax, run, name in ((axes[0], goal, "goal"), (axes[1], conn, "connectivity")):
        for i in range(run.positions.shape[1]):
            ax.plot(run.positions[:, i, 0], run.positions[:, i, 1], lw=0.7)
        ax.scatter(*m.starts.T, s=12, c="k", marker="o", label="start")
        ax.scatter(*m.goals.T, s=18, c="r", marker="x", label="goal")
        ax.scatter(*run.positions[-1].T, s=10, c="b", marker=".", label="end")
        ax.set(title=f"{m.name}: {name}", aspect="equal")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(paths[1], dpi=120)
    plt.close("all")
    return paths


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50])
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3, 4, 5])
    ap.add_argument("--kinds", nargs="+", default=["spread", "split", "march"])
    ap.add_argument("--period", type=float, default=0.2, help="seconds per round")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1)
    ap.add_argument("--figures", type=Path, help="write the two figures into this folder")
    args = ap.parse_args()
    jobs = [(k, n, s, args.period) for k in args.kinds for n in args.sizes for s in args.seeds]
    with ProcessPoolExecutor(args.jobs) as pool:
        results = list(pool.map(one_mission, jobs))
    print(f"defaults: {ControlParams()}; lag D + 1; period {args.period} s; drop {DROP:.0%}")
    print(
        "| kind | n | faults | controller | stayed connected | connected | min lambda_2 | "
        "min weighted | "
        "reached, mean time (s) | time / goal's (mean/max) | path | "
        "cut vertex killed, team cut, most rounds to reconnect |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    for k in args.kinds:
        for n in args.sizes:
            mine = [row for res in results if res["key"][:2] == (k, n) for row in res["rows"]]
            for cond in CONDITIONS:
                for c in CONTROLLERS:
                    rows = [r for r in mine if r["cond"] == cond and r["ctl"] == c]
                    print(table_row(rows))
    for k in args.kinds:
        for n in args.sizes:
            rho = [res["rho"] for res in results if res["key"][:2] == (k, n)]
            print(f"rho {k} {n}: max {max(rho):.3f}/s, mean {statistics.mean(rho):.3f}/s")
    shown = [res for res in results if "figure" in res]
    if args.figures is not None and shown:
        middle = shown[len(shown) // 2]
        for path in figures(*middle["figure"], args.figures):
            print(f"wrote {path}")


if __name__ == "__main__":
    main()
