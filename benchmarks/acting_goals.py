"""Issue 28's goals for a team that acts, measured with real robots and printed (docs/acting.md
"The goals, measured").

    .venv/bin/python benchmarks/acting_goals.py [--sizes 10 20 50] [--kinds spread split march]
        [--seeds 1 2] [--faults none kill drop] [--period-ms 200] [--speed 0.5]
        [--controllers goal connectivity] [--lockstep] [--out FILE.jsonl]

For each size, kind and seed a mission is drawn (agent/mission.py `generate`, the default
range, ``--speed``), and each controller runs it with the flood (real robots on loopback,
``orchestrator run MISSION --controller KIND``) for as long as the farthest goal takes at
the speed limit, plus 50 % and 10 s. ``--faults``: ``none``; ``kill``: at half the run, the
robot that the batch form (agent/closed_loop.py, the connectivity controller) predicts to
be the cut vertex with the most balanced split then (else the most linked robot);
``drop``: 5 % of every robot's states dropped (``--drop robot=*,p=0.05``). Per run, from
the summary's ``mission``: the share of rounds connected, the longest split, the least true
lambda_2, the time until every running robot was at its goal (and its ratio to ``goal``'s
on the same mission where ``goal`` stayed connected), the share at their goals, the mean
path; and the summary's warnings (``period``: rounds longer than the period); the JSON
lines add the run's wall-clock seconds (``wall_s``) and the ``missed`` warning's line.
``--lockstep`` runs the rounds off the clock (each begins when the last ends; the period
is the world's time step only). One JSON line per run goes to ``--out`` when given.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent import mission as missions  # noqa: E402
from agent.closed_loop import closed_loop  # noqa: E402
from agent.graphs import geometric_links  # noqa: E402
from orchestrator.options import AUTO  # noqa: E402
from orchestrator.team import Team  # noqa: E402


def cut_vertices(adj: np.ndarray) -> list[tuple[int, int]]:
    """(the smaller side's size, k) for each robot k whose removal disconnects ``adj``."""
    n, out = len(adj), []
    for k in range(n):
        keep = [i for i in range(n) if i != k]
        seen, todo = {keep[0]}, [keep[0]]
        while todo:
            u = todo.pop()
            for v in np.flatnonzero(adj[u]):
                if v != k and int(v) not in seen:
                    seen.add(int(v))
                    todo.append(int(v))
        if len(seen) < n - 1:
            out.append((min(len(seen), n - 1 - len(seen)), k))
    return out


def victim(m: missions.Mission, at_round: int, period_s: float) -> str:
    """The robot to kill at ``at_round``: the cut vertex with the most balanced split of
    the graph the batch form (agent/closed_loop.py, the connectivity controller, lag D + 1)
    predicts for that round, else the most linked robot of that graph."""
    run = closed_loop(m.starts, m.goals, m.radius, m.speed, "connectivity", at_round + 1,
                      period_s, lag="diameter")  # fmt: skip
    adj = geometric_links(run.positions[at_round], m.radius)
    cuts = cut_vertices(adj)
    k = max(cuts)[1] if cuts else int(np.argmax(adj.sum(axis=1)))
    return m.ids[k]


def duration(m: missions.Mission) -> float:
    far = float(np.linalg.norm(m.goals - m.starts, axis=1).max())
    return 1.5 * far / m.speed + 10.0


def run_one(path: Path, m: missions.Mission, controller: str, fault: str, args: Any,
            runs: Path) -> dict[str, Any]:  # fmt: skip
    d = duration(m)
    team = Team.from_file(
        path, estimator="flood", weights=AUTO, controller=controller,
        period_ms=args.period_ms, duration_s=d, runs_dir=runs, insecure=True, quiet=True,
        lockstep=args.lockstep,
    )  # fmt: skip
    rounds = math.ceil(d * 1e3 / args.period_ms)
    if fault == "kill":
        at = rounds // 2
        team = team.kill(victim(m, at, args.period_ms / 1e3), at_round=at)
    elif fault == "drop":
        team = team.fault("drop", robot="*", p=0.05)
    t0 = time.monotonic()
    s = team.run(picture=args.pictures)
    wall = time.monotonic() - t0
    mi = s.mission
    assert mi is not None
    return {
        "mission": m.name, "robots": len(m.ids), "kind": m.meta.get("generator"),
        "controller": controller, "fault": fault, "rounds": rounds,
        "connected": mi.connected, "longest_split": mi.longest_disconnected,
        "min_lambda2": mi.min_lambda2, "goal_time_s": mi.goal_time_s, "reached": mi.reached,
        "path_mean": mi.path_mean, "modes": mi.modes, "status": s.status,
        "warnings": [w.kind for w in s.warnings], "wall_s": round(wall, 1),
        "missed": next((w.message for w in s.warnings if w.kind == "missed"), None),
        "lockstep": args.lockstep, "run_dir": str(s.run_dir),
    }  # fmt: skip


def table(rows: list[dict[str, Any]]) -> list[str]:
    """The markdown table, with goal's time on the same mission for the ratio."""
    goal_time = {
        (r["mission"], r["fault"]): r["goal_time_s"]
        for r in rows
        if r["controller"] == "goal" and r["connected"] == 1.0
    }
    out = [
        "| mission | controller | fault | connected | longest split (rounds) | min lambda_2 "
        "| all at goals (s) | / goal's | reached | mean path |",
        "|---|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        t, g = r["goal_time_s"], goal_time.get((r["mission"], r["fault"]))
        ratio = f"{t / g:.2f}" if t is not None and g else "-"
        out.append(
            f"| {r['mission']} | {r['controller']} | {r['fault']} | {100 * r['connected']:.0f} % "
            f"| {r['longest_split']} | {r['min_lambda2']:.4f} | "
            f"{'never' if t is None else f'{t:.1f}'} | {ratio} | {100 * r['reached']:.0f} % "
            f"| {r['path_mean']:.2f} |"
        )
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 50])
    ap.add_argument("--kinds", nargs="+", default=list(missions.KINDS))
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--faults", nargs="+", default=["none"], choices=["none", "kill", "drop"])
    ap.add_argument("--controllers", nargs="+", default=["goal", "connectivity"])
    ap.add_argument("--period-ms", type=float, default=200.0)
    ap.add_argument("--speed", type=float, default=0.5)
    ap.add_argument("--lockstep", action="store_true", help="rounds off the clock")
    ap.add_argument("--pictures", action="store_true", help="draw each run's pictures")
    ap.add_argument("--out", type=Path, help="one JSON line per run")
    args = ap.parse_args()
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory(prefix="acting-goals-") as tmp:
        for n in args.sizes:
            for kind in args.kinds:
                for seed in args.seeds:
                    m = missions.generate(kind, n, seed, speed=args.speed)
                    path = Path(tmp) / f"{m.name}.json"
                    missions.write(path, m)
                    for fault in args.faults:
                        for controller in args.controllers:
                            row = run_one(path, m, controller, fault, args, Path(tmp) / "runs")
                            rows.append(row)
                            print(json.dumps(row), flush=True, file=sys.stderr)
                            if args.out:
                                with args.out.open("a") as f:
                                    f.write(json.dumps(row) + "\n")
    print("\n".join(table(rows)))


if __name__ == "__main__":
    main()
