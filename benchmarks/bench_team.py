"""Benchmark fault-free teams: ``python benchmarks/bench_team.py [--sizes 10 25 50 100]``.

For each team size, one run of a random geometric team (mean degree about 8) with the
given weights (default: the shipped weights/local-T8.l2w; random weights of the same shape
when it is absent): time to all ready, median time per round, total wall time, RSS per
agent, messages missing. Then the CLI's command-to-printed-report time for a 10-robot run.
With the floor on (the default; --no-floor skips it, about 10 s a link mode), it first
measures zenoh_msg_cpu.py's put and receive CPU per message (the agent's receive path, three
pairs) in the same link mode, and each row shows its topology's round floor and the median
round against it (issue 15's goal: within 1.5x at 10 robots).
Targets on a 2-core machine: 10 robots T = 8 command to report < 2 s, rounds < 1 ms at 10
robots, a 100-robot team that completes with no missing message.
"""

from __future__ import annotations

import argparse
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from agent.weights import ModelConfig, write_weights
from orchestrator.generate import random_geometric
from orchestrator.options import PAPER_WEIGHTS as DEFAULT_WEIGHTS
from orchestrator.team import Team

REPO = Path(__file__).resolve().parents[1]


def weights_file(path: Path | None, tmp: Path) -> Path:
    """The weights to run: the given or shipped file, else random local T = 8 weights."""
    if path is not None:
        return path
    if DEFAULT_WEIGHTS.exists():
        return DEFAULT_WEIGHTS
    print(f"note: {DEFAULT_WEIGHTS} is absent; using random local T = 8 weights")
    cfg = ModelConfig(steps=8)
    rng = np.random.default_rng(0)
    tensors = {k: rng.normal(0, 0.1, s) for k, s in cfg.tensor_shapes().items()}
    return write_weights(tmp / "random-local-T8.l2w", cfg, tensors, {"note": "benchmark"})


def smaps(pid: int) -> tuple[float, float]:
    """(PSS, private) MB of one process, from /proc/<pid>/smaps_rollup."""
    pss = private = 0
    try:
        with open(f"/proc/{pid}/smaps_rollup") as fh:
            for line in fh:
                key, _, rest = line.partition(":")
                if key == "Pss":
                    pss = int(rest.split()[0])
                elif key in ("Private_Clean", "Private_Dirty"):
                    private += int(rest.split()[0])
    except OSError:
        pass
    return pss / 1024, private / 1024


def team_topology(n: int, seed: int):
    """The benchmark's team of ``n``: random geometric, mean degree about 8."""
    radius = math.sqrt(8.0 / (math.pi * n))
    return random_geometric(n, radius, seed=seed, max_tries=10_000)


def bench_team(topo, weights: Path, runs: Path, insecure: bool, spawn: str) -> Team:
    """The benchmarks' team run: no picture, a ready deadline that grows with the team."""
    return Team(
        topo, weights=weights, runs_dir=runs, picture=False,
        insecure=insecure, spawn=spawn, ready_timeout_s=max(60.0, 0.5 * len(topo)),
    )  # fmt: skip


def one_team(
    n: int, weights: Path, runs: Path, seed: int, insecure: bool = False, spawn: str = "fork"
) -> dict[str, float]:
    topo = team_topology(n, seed)
    t0 = time.perf_counter()
    team = bench_team(topo, weights, runs, insecure, spawn)
    with team.start() as run:
        ready = run.wait_ready()
        mem = [smaps(c.pid) for c in run.sup.children.values()]
        if ready:
            run.start()
            run.wait()
        s = run.finish()
    wall = time.perf_counter() - t0
    t = s["timings"]
    rounds = [r["rounds_completed"] for r in s.robots.values()]
    return {
        "robots": n,
        "links": len(topo.links),
        "status": s.status,
        "ready_s": t["ready_s"],
        "round_ms": t["round_median_ms"],
        "rounds_s": t["rounds_s"],
        "wall_s": wall,
        "rss_mean": t["rss_mb_mean"],
        "rss_max": t["rss_mb_max"],
        "missing": sum(r["missing"] for r in s.robots.values()),
        "min_rounds": min(rounds),
        "credentials_s": s["security"]["credentials_s"] or 0.0,
        "spawn_s": t["spawn_s"] or float("nan"),
        "pss_mb": sum(m[0] for m in mem) / max(len(mem), 1),
        "private_mb": sum(m[1] for m in mem) / max(len(mem), 1),
    }


def floor_cells(row: dict, per_msg: tuple[float, float] | None) -> str:
    """The row's round floor (zenoh_msg_cpu.py's formula) and its median round against it."""
    if per_msg is None:
        return ""
    from zenoh_msg_cpu import floor_ms

    floor = floor_ms(int(row["robots"]), int(row["links"]), *per_msg)
    return f" {floor:>8.2f} {row['round_ms'] / floor:>7.2f}"


def command_to_report(weights: Path, runs: Path) -> float:
    """Seconds from starting ``orchestrator run topologies/rgg10.json`` to its last line."""
    argv = [sys.executable, "-m", "orchestrator", "run", str(REPO / "topologies/rgg10.json")]
    argv += ["--weights", str(weights), "--runs-dir", str(runs), "--no-progress"]
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    took = float("nan")
    for line in proc.stdout:
        if line.startswith("status:"):
            took = time.perf_counter() - t0
    proc.wait(timeout=120)
    return took


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[10, 25, 50, 100, 250])
    p.add_argument("--weights", type=Path, help="weights file (default: the shipped T = 8)")
    p.add_argument("--seed", type=int, default=1, help="topology seed")
    p.add_argument("--repeat", type=int, default=3, help="command-to-report repetitions")
    p.add_argument(
        "--spawn",
        choices=("both", "fork", "exec"),
        default="both",
        help="how robots start: forked from the zygote (the default of a run), exec'd, or both",
    )
    p.add_argument(
        "--security",
        choices=("both", "tls", "insecure"),
        default="both",
        help="links: mutual TLS + ACL (the default of a run), plain tcp, or both side by side",
    )
    p.add_argument(
        "--floor",
        action=argparse.BooleanOptionalAction,
        default=True,
        help="measure zenoh_msg_cpu.py's per-message CPU first and show each round against "
        "that floor (default on)",
    )
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="bench-team-") as tmp:
        runs = Path(tmp) / "runs"
        weights = weights_file(args.weights, Path(tmp))
        print(f"weights {weights}")
        head = (
            f"{'robots':>6} {'links':>5} {'spawn':>5} {'security':>8} {'creds s':>7} "
            f"{'spawn s':>7} {'ready s':>8} {'round ms':>9} {'rounds s':>9} "
            f"{'wall s':>7} {'PSS MB':>6} {'priv MB':>7} {'RSS MB/agent':>13} {'missing':>7} status"
        )
        modes = {"both": (False, True), "tls": (False,), "insecure": (True,)}[args.security]
        per_msg: dict[bool, tuple[float, float]] = {}
        if args.floor:
            from zenoh_msg_cpu import measure

            for insecure in modes:
                put, recv = per_msg[insecure] = measure("tcp" if insecure else "tls")
                print(
                    f"floor ({'tcp' if insecure else 'tls'}, zenoh_msg_cpu.py agent mode): put "
                    f"{put:.1f} us, receive {recv:.1f} us CPU a message",
                    flush=True,
                )
            head += f" {'floor ms':>8} {'x floor':>7}"
        print(head)
        spawns = {"both": ("fork", "exec"), "fork": ("fork",), "exec": ("exec",)}[args.spawn]
        for n, sp, insecure in ((n, sp, m) for n in args.sizes for sp in spawns for m in modes):
            try:
                r = one_team(n, weights, runs, args.seed, insecure, sp)
            except ValueError as exc:  # the plan's memory check: this path stops here
                print(f"{n:>6} {'':>5} {sp:>5} {'tcp' if insecure else 'tls':>8} not run: {exc}")
                continue
            print(
                f"{r['robots']:>6} {r['links']:>5} {sp:>5} {'tcp' if insecure else 'tls':>8} "
                f"{r['credentials_s']:>7.2f} {r['spawn_s']:>7.2f} {r['ready_s']:>8.2f} "
                f"{r['round_ms']:>9.2f} "
                f"{r['rounds_s']:>9.2f} {r['wall_s']:>7.2f} "
                f"{r['pss_mb']:>6.1f} {r['private_mb']:>7.1f} "
                f"{r['rss_mean']:>6.1f} (max {r['rss_max']:.0f}) {r['missing']:>7} {r['status']}"
                + ("" if r["min_rounds"] == 8 else f" (min rounds {r['min_rounds']})")
                + floor_cells(r, per_msg.get(insecure)),
                flush=True,
            )
        times = [command_to_report(weights, runs) for _ in range(args.repeat)]
        print(
            "command to printed report, rgg10, T = 8: "
            + ", ".join(f"{x:.2f}" for x in times)
            + f" s (median {float(np.median(times)):.2f} s; target < 2 s)"
        )


if __name__ == "__main__":
    main()
