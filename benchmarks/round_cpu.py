"""Where a round's time goes: CPU each agent burns during its rounds, for one team run.

    .venv/bin/python benchmarks/round_cpu.py [--topology topologies/rgg10.json] [--profile]

Runs the team through the orchestrator with every agent wrapped so that it records the
wall time and the process CPU time (all threads: Python and Zenoh's) of its round loop,
and with --profile a cProfile of it (``<out>/<robot>.prof``). Prints per-agent CPU, the
team's total and the lower bound that total puts on a round on this machine's cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

WRAPPER = """
import cProfile, json, sys, time
import agent.runtime as rt
from agent.__main__ import main
out, profile = sys.argv.pop(1), sys.argv.pop(1) == "1"
rid = sys.argv[sys.argv.index("--id") + 1]
rounds = rt.Robot._rounds
def timed(self):
    prof = cProfile.Profile() if profile else None
    wall, cpu = time.perf_counter(), time.process_time()
    if prof: prof.enable()
    rounds(self)
    if prof: prof.disable(); prof.dump_stats(f"{out}/{rid}.prof")
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    rec = {"wall_ms": 1e3 * wall, "cpu_ms": 1e3 * cpu}
    open(f"{out}/{rid}.json", "w").write(json.dumps(rec))
rt.Robot._rounds = timed
sys.exit(main(sys.argv[1:]))
"""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--topology", default="topologies/rgg10.json")
    p.add_argument("--weights", default="weights/local-T8.l2w")
    p.add_argument("--profile", action="store_true", help="also write a cProfile per agent")
    p.add_argument(
        "--progress-every",
        type=int,
        default=None,
        help="the run's --progress-every (default: its own)",
    )
    p.add_argument("--insecure", action="store_true", help="plain tcp instead of TLS")
    p.add_argument(
        "--agree-rounds",
        type=int,
        default=0,
        help="agreement rounds after the model's T (default 0: model rounds only, so the CPU "
        "per round is the model round's)",
    )
    ns = p.parse_args()
    from orchestrator import Team

    out = Path(tempfile.mkdtemp(prefix="round-cpu-"))
    wrapper = out / "wrapper.py"
    wrapper.write_text(WRAPPER)
    cmd = (sys.executable, str(wrapper), str(out), "1" if ns.profile else "0")
    summary = Team.from_file(
        ns.topology,
        weights=ns.weights,
        runs_dir=str(out / "runs"),
        agent_command=cmd,
        picture=False,
        progress=False,
        insecure=ns.insecure,
        agree_rounds=ns.agree_rounds,
        **({} if ns.progress_every is None else {"progress_every": ns.progress_every}),
    ).run()
    recs = {f.stem: json.loads(f.read_text()) for f in sorted(out.glob("*.json"))}
    steps = max(r["rounds_completed"] for r in summary.robots.values())
    cpus = [r["cpu_ms"] for r in recs.values()]
    print(f"{ns.topology}: {len(recs)} agents, T = {steps}, status {summary.status}")
    print(f"median round (from the logs): {summary['timings']['round_median_ms']:.2f} ms")
    for rid, r in recs.items():
        print(f"  agent {rid:>4}: rounds wall {r['wall_ms']:7.1f} ms, CPU {r['cpu_ms']:6.1f} ms")
    total, cores = sum(cpus), os.cpu_count() or 1
    print(
        f"CPU per agent per round: {total / len(cpus) / steps:.2f} ms; team total {total:.1f} ms"
        f" over {cores} cores: a round cannot be shorter than {total / cores / steps:.2f} ms"
    )
    if ns.profile:
        print(f"profiles: {out}/<robot>.prof (python -m pstats)")


if __name__ == "__main__":
    main()
