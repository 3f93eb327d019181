"""How late timed faults fire under load: the lag (when the signal went, less when it was due).

    python benchmarks/fault_lag.py [--topology topologies/rgg50.json] [--runs 3]
                                   [--period-ms 20] [--spawn fork|exec]

The load is the run itself: 50 robots on this machine's cores, rounds every 20 ms, the
orchestrator spawning, collecting results and sampling memory meanwhile. Each run has a
kill at t = 0.2 s and a stall at t = 0.1 s for 1,000 ms (robots 33 and 46 of rgg50; the
faults of issue 25); the injector's timer thread (orchestrator/inject.py) fires them. For
each signal it prints the lag of every run (``lag_s`` of summary.json's fault events),
then the median and the largest over all runs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
from pathlib import Path

from orchestrator.team import Team

REPO = Path(__file__).resolve().parents[1]


def one(topology: Path, runs: Path, period_ms: float, spawn: str) -> dict[str, float]:
    """One run; the lag of each signal the orchestrator sent, by event."""
    team = Team.from_file(topology, runs_dir=runs, picture=False, spawn=spawn)
    summary = team.period(period_ms).kill(33, at_time=0.2).stall(46, 1000, at_time=0.1).run()
    lags: dict[str, float] = {}
    for fault in summary["faults"]:
        for e in fault["fired"]:
            if isinstance(e.get("lag_s"), (int, float)):
                lags[f"{fault['kind']} {e['event']}"] = float(e["lag_s"])
    return lags


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0], allow_abbrev=False)
    p.add_argument("--topology", type=Path, default=REPO / "topologies" / "rgg50.json")
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--period-ms", type=float, default=20.0)
    p.add_argument("--spawn", choices=("fork", "exec"), default="fork")
    args = p.parse_args()
    table: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for n in range(args.runs):
            lags = one(args.topology, Path(tmp), args.period_ms, args.spawn)
            print(f"run {n}: " + ", ".join(f"{k} {v * 1e3:.1f} ms" for k, v in lags.items()))
            for k, v in lags.items():
                table.setdefault(k, []).append(v)
    print(f"{'signal':<20} {'median ms':>10} {'max ms':>8}  ({args.runs} runs)")
    for k, vs in table.items():
        print(f"{k:<20} {statistics.median(vs) * 1e3:>10.1f} {max(vs) * 1e3:>8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
