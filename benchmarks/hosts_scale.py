"""A team on one host against the same team over H hosts (``--hosts``), side by side (root).

    python benchmarks/hosts_scale.py [--sizes 250 1000] [--hosts 4] [--seed 3] [--exec-row]

The hosts are network namespaces (orchestrator/netns/lab.py: one per host, its own address
on one bridge, and one for the orchestrator), robots placed round robin, TLS on: each host's
worker (orchestrator/worker.py) forks its robots from its own zygote. For each size it runs
the benchmark team (benchmarks/bench_team.py `team_topology`: random geometric, mean degree
about 8; the shipped weights, `--weights auto`'s choice for the size) first on one host
(``orchestrator run`` on loopback), then over the hosts, and prints the start (spawn and
ready), the rounds (all of them, the median round), the run's wall time, the peak PSS of
every process of the run (robots, zygotes, workers) per robot, the states missing, and the
largest difference between the two runs' estimates and agreed estimates. The hosts share
this machine's cores, so the difference is the overhead of the workers, not a speed-up.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

from bench_team import smaps, team_topology

from orchestrator.netns.lab import Lab

REPO = Path(__file__).resolve().parents[1]


def run_pids(run_id: str) -> list[int]:
    """PIDs of the processes marked GNNL2_RUN=<run id> (robots, zygotes, workers)."""
    mark, found = f"GNNL2_RUN={run_id}".encode(), []
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/environ", "rb") as fh:
                    if mark in fh.read().split(b"\0"):
                        found.append(int(entry))
            except OSError:
                continue
    return found


class PeakPss:
    """Samples the run's total PSS every 2 s in a thread; ``peak`` MB."""

    def __init__(self, run_id: str) -> None:
        self.run_id, self.peak, self._stop = run_id, 0.0, threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.wait(2.0):
            self.peak = max(self.peak, sum(smaps(p)[0] for p in run_pids(self.run_id)))

    def stop(self) -> float:
        self._stop.set()
        self._thread.join()
        return self.peak


def run_once(topo: Path, runs: Path, run_id: str, extra: list[str], ns: str | None) -> dict:
    """``orchestrator run TOPO --json`` (in namespace ``ns``); its summary and figures."""
    argv = [sys.executable, "-m", "orchestrator", "run", str(topo), "--runs-dir", str(runs),
            "--run-id", run_id, "--json", "--no-picture", "--no-progress", *extra]  # fmt: skip
    if ns is not None:
        argv = ["ip", "netns", "exec", ns, *argv]
    pss = PeakPss(run_id)
    t0 = time.perf_counter()
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    peak = pss.stop()
    if not done.stdout:
        raise SystemExit(f"{run_id}: no summary: {done.stderr[-2000:]}")
    s = json.loads(done.stdout)
    return {"summary": s, "wall_s": wall, "pss_mb": peak / len(s["robots"])}


def row(label: str, r: dict) -> str:
    s, t = r["summary"], r["summary"]["timings"]
    missing = sum(x["missing"] for x in s["robots"].values())
    return (
        f"{label:<10} {s['topology']['robots']:>6} {t['spawn_s']:>8.2f} {t['ready_s'] or 0:>8.2f} "
        f"{t['rounds_s'] or 0:>9.2f} {t['round_median_ms'] or 0:>10.1f} {t['total_s']:>8.2f} "
        f"{r['wall_s']:>7.1f} {r['pss_mb']:>7.1f} {missing:>7} {s['status']}"
    )


def diff(a: dict, b: dict, key: str) -> float:
    ra, rb = a["summary"]["robots"], b["summary"]["robots"]
    return max(abs((ra[k][key] or 0.0) - (rb[k][key] or 0.0)) for k in ra)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 1000])
    ap.add_argument("--hosts", type=int, default=4)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--skip-one-host", action="store_true", help="the hosts' rows alone")
    ap.add_argument(
        "--exec-row", action="store_true",
        help="also one host with --spawn exec: a fresh interpreter per robot, the least a "
        "launcher per robot (ssh, srun) costs",
    )  # fmt: skip
    args = ap.parse_args()
    lab = Lab(args.hosts, tag=f"b{os.getpid() % 100000}")
    lab.remove()
    with tempfile.TemporaryDirectory(prefix="hosts-scale-") as tmp:
        work = Path(tmp)
        (work / "hostdirs").mkdir()
        try:
            lab.create()
            hosts = lab.write_hosts_file(
                work / "hosts.json", 17448, sys.executable, work / "hostdirs"
            )
            print(f"{'run':<10} {'robots':>6} {'spawn s':>8} {'ready s':>8} {'rounds s':>9} "
                  f"{'round ms':>10} {'total s':>8} {'wall s':>7} {'PSS MB':>7} {'missing':>7} "
                  "status")  # fmt: skip
            for n in args.sizes:
                topo = work / f"team{n}.json"
                team_topology(n, args.seed).write(topo)
                one = None
                if not args.skip_one_host:
                    one = run_once(topo, work / "runs", f"one-{n}", [], None)
                    print(row("one host", one), flush=True)
                if args.exec_row:
                    ex = run_once(topo, work / "runs", f"exec-{n}", ["--spawn", "exec"], None)
                    print(row("exec", ex), flush=True)
                over = run_once(
                    topo, work / "runs", f"hosts-{n}", ["--hosts", str(hosts)], lab.orch
                )
                print(row(f"{args.hosts} hosts", over), flush=True)
                if one is not None:
                    print(f"  |estimate difference| max {diff(one, over, 'estimate'):.1e}, "
                          f"|agreed difference| max {diff(one, over, 'agreed'):.1e}",
                          flush=True)  # fmt: skip
        finally:
            lab.remove()
    print(f"namespaces left: {lab.left()}")


if __name__ == "__main__":
    main()
