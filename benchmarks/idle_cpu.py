"""Idle CPU of a ready team against the Zenoh lease (issue 15).

    python benchmarks/idle_cpu.py [--sizes 50 100] [--leases 1000 4000 10000] [--seconds 5]

For each team size and lease: a random geometric team (mean degree about 8) is spawned and
made ready, but not started; then the CPU time (utime + stime, /proc/<pid>/stat) its agents
use over ``--seconds`` is read. Printed: ms of CPU per second per robot, and for the whole
team as a share of this machine's cores. Keep-alive is 4 per lease (agent/transport.py).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from orchestrator.generate import random_geometric  # noqa: E402
from orchestrator.options import AUTO  # noqa: E402
from orchestrator.team import Team  # noqa: E402

TICK = os.sysconf("SC_CLK_TCK")


def cpu_s(pid: int) -> float:
    try:
        with open(f"/proc/{pid}/stat") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / TICK


def one(n: int, lease: int, seconds: float, runs: Path) -> float:
    topo = random_geometric(n, math.sqrt(8.0 / (math.pi * n)), seed=1, max_tries=10_000)
    team = Team(
        topo, estimator="classical", weights=AUTO, rounds=3, runs_dir=runs, picture=False,
        lease_ms=lease, ready_timeout_s=300,
    )  # fmt: skip
    with team.start() as run:
        assert run.wait_ready(), "the team did not get ready"
        time.sleep(1.0)  # let the start-up settle
        pids = [c.pid for c in run.sup.children.values()]
        before = sum(cpu_s(p) for p in pids)
        time.sleep(seconds)
        used = sum(cpu_s(p) for p in pids) - before
        run.start()
        run.wait()
    return used / seconds / n * 1000.0  # ms of CPU per second per robot


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--sizes", type=int, nargs="+", default=[50, 100])
    p.add_argument("--leases", type=int, nargs="+", default=[1000, 4000, 10000])
    p.add_argument("--seconds", type=float, default=5.0)
    ns = p.parse_args()
    cores = os.cpu_count() or 1
    print(f"{'robots':>6} {'lease ms':>8} {'CPU ms/s per robot':>19} {'team, share of cores':>21}")
    with tempfile.TemporaryDirectory(prefix="idle-cpu-") as tmp:
        for n in ns.sizes:
            for lease in ns.leases:
                per = one(n, lease, ns.seconds, Path(tmp) / "runs")
                print(f"{n:>6} {lease:>8} {per:>19.2f} {n * per / 1000 / cores:>20.0%}", flush=True)


if __name__ == "__main__":
    main()
