"""Where a team's start goes: CPU from the run's creation to every ready token, by process
and by thread, for one run of a random geometric team (bench_team.py's teams).

    .venv/bin/python benchmarks/start_cpu.py [--robots 100] [--seed 1] [--insecure]
        [--spawn fork|exec]

Prints the start's wall time, the whole machine's user, system and interrupt CPU over it
(/proc/stat), the orchestrator's, the zygote's and the robots' own CPU, and the robots'
CPU by thread name summed over the team (zenoh's threads by name, the
agent's main thread as "main" and its reader thread as "python"; from
/proc/<pid>/task/*/schedstat, nanoseconds). Two cores must do all of it before the team
is ready, which is what bounds issue 15's "100 robots ready in 1.5 s".
"""

from __future__ import annotations

import argparse
import collections
import os
import tempfile
import time
from pathlib import Path

from bench_team import bench_team, team_topology, weights_file
from threadcpu import by_name, threads

HZ = os.sysconf("SC_CLK_TCK")


def process_cpu(pid: int) -> float:
    """CPU-s of one process so far, all its live threads."""
    return sum(s for _, s in threads(pid).values())


def machine() -> list[float]:
    """CPU-s of the whole machine so far: user, nice, system, idle, iowait, irq, softirq."""
    with open("/proc/stat") as fh:
        return [int(x) / HZ for x in fh.readline().split()[1:8]]


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=100)
    p.add_argument("--seed", type=int, default=1, help="topology seed")
    p.add_argument("--weights", help="weights file (default: the shipped T = 8)")
    p.add_argument("--insecure", action="store_true", help="plain tcp instead of TLS + ACL")
    p.add_argument("--spawn", choices=("fork", "exec"), default="fork")
    args = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="start-cpu-") as tmp:
        topo = team_topology(args.robots, args.seed)
        weights = weights_file(Path(args.weights) if args.weights else None, Path(tmp))
        team = bench_team(topo, weights, Path(tmp) / "runs", args.insecure, args.spawn)
        m0, t0, me0 = machine(), time.monotonic(), process_cpu(os.getpid())
        with team.start() as run:
            ready = run.wait_ready()
            t1, m1, me1 = time.monotonic(), machine(), process_cpu(os.getpid())
            pids = [c.pid for c in run.sup.children.values()]
            robots = [process_cpu(pid) for pid in pids]
            zygote = run.sup.zygote
            zy = process_cpu(zygote.pid) if zygote is not None else 0.0
            per_thread: collections.Counter[str] = collections.Counter()
            for pid in pids:
                per_thread.update(by_name(threads(pid)))
            run.finish()
    d = [b - a for a, b in zip(m0, m1, strict=True)]
    link = "tcp" if args.insecure else "mutual TLS + ACL"
    print(f"{len(topo)} robots, {len(topo.links)} links, {args.spawn}, {link}")
    print(f"{'ready' if ready else 'NOT ready'} {t1 - t0:.2f} s after the run's creation")
    print(
        f"machine: user {d[0] + d[1]:.2f}, system {d[2]:.2f}, irq {d[5] + d[6]:.2f}, "
        f"idle {d[3]:.2f} CPU-s"
    )
    print(
        f"orchestrator {me1 - me0:.2f} CPU-s, zygote {zy:.2f}, robots {sum(robots):.2f} "
        f"({1e3 * sum(robots) / len(robots):.1f} ms each)"
    )
    total = sum(per_thread.values())
    print(f"robots by thread ({total:.2f} CPU-s in all):")
    for name, s in per_thread.most_common():
        if s >= 0.005:
            print(f"  {name:>8}: {s:5.2f} CPU-s ({1e3 * s / len(pids):5.1f} ms a robot)")


if __name__ == "__main__":
    main()
