"""Where a round's time goes: CPU each agent burns during its rounds, for one team run.

    .venv/bin/python benchmarks/round_cpu.py [--topology topologies/rgg10.json] [--profile]
        [--split] [--agree-rounds K] [--progress-every K] [--insecure]

Runs the team through the orchestrator with every agent wrapped so that it records the
wall time and the process CPU time (all threads: Python and Zenoh's) of its round loop,
and with --profile a cProfile of it (``<out>/<robot>.prof``, timed by the main thread's
own CPU). Prints per-agent CPU, the same split by thread (zenoh's threads by name, from
/proc/self/task/*/schedstat), with --split the main thread's CPU by part (put, decode,
model, log, ...), the team's total and the lower bound that total puts on a round on this
machine's cores.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
from pathlib import Path

WRAPPER = """
import cProfile, json, os, sys, time
sys.path.insert(0, BENCH_DIR)
from threadcpu import by_name, threads
import agent.runtime as rt
from agent.__main__ import main
out, profile, split = sys.argv.pop(1), sys.argv.pop(1) == "1", sys.argv.pop(1) == "1"
rid = sys.argv[sys.argv.index("--id") + 1]
rounds = rt.Robot._rounds
parts = {}
def part(owner, attr, name):
    # the main thread's own CPU inside owner.attr, accumulated under name
    inner = getattr(owner, attr)
    def wrapped(*args, **kwargs):
        t0 = time.thread_time_ns()
        try:
            return inner(*args, **kwargs)
        finally:
            parts[name] = parts.get(name, 0) + time.thread_time_ns() - t0
    setattr(owner, attr, wrapped)
if split:
    import agent.algorithms, agent.log, agent.wire
    part(rt.Robot, "_put", "progress put")
    part(rt.Robot, "_send", "state put")
    part(agent.wire.Inbox, "offer", "decode and offer a state")
    part(rt.Robot, "_handle", "handle an event (offer included)")
    part(rt.wire, "encode", "encode")
    part(agent.log.JsonLog, "write", "log a record")
    part(rt.Robot, "_round_record", "round record")
    part(agent.algorithms.Learned, "step", "model step")
    part(agent.algorithms.Learned, "round_estimate", "round estimate")
def timed(self):
    # the main thread's own CPU, not wall time: on a loaded machine wall time is mostly waiting
    prof = cProfile.Profile(time.thread_time) if profile else None
    wall, cpu, before = time.perf_counter(), time.process_time(), threads()
    if prof: prof.enable()
    rounds(self)
    if prof: prof.disable(); prof.dump_stats(f"{out}/{rid}.prof")
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    ms = {k: 1e3 * v for k, v in by_name(threads(), before).items()}
    rec = {"wall_ms": 1e3 * wall, "cpu_ms": 1e3 * cpu, "threads_ms": ms}
    rec["parts_ms"] = {k: v / 1e6 for k, v in parts.items()}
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
    p.add_argument(
        "--split",
        action="store_true",
        help="also time the parts of the main thread's round (its own CPU, thread_time)",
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
    wrapper.write_text(WRAPPER.replace("BENCH_DIR", repr(str(Path(__file__).parent))))
    cmd = (
        sys.executable,
        str(wrapper),
        str(out),
        "1" if ns.profile else "0",
        "1" if ns.split else "0",
    )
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
    names: dict[str, float] = {}
    for r in recs.values():
        for name, ms in r["threads_ms"].items():
            names[name] = names.get(name, 0.0) + ms
    print("CPU per agent per round by thread (schedstat; Python's own threads are 'python'):")
    for name, ms in sorted(names.items(), key=lambda kv: -kv[1]):
        if ms / len(recs) / steps >= 0.0005:  # zenoh's idle pool threads: not listed
            print(f"  {name:>16}: {ms / len(recs) / steps:.3f} ms")
    if ns.split:
        split: dict[str, float] = {}
        for r in recs.values():
            for name, ms in r["parts_ms"].items():
                split[name] = split.get(name, 0.0) + ms
        print(
            "main thread, its own CPU per agent per round, by part (the handling includes "
            "the offer; the rest is the loop, the model and the waits):"
        )
        for name, ms in sorted(split.items(), key=lambda kv: -kv[1]):
            print(f"  {name:>34}: {ms / len(recs) / steps:.3f} ms")
    total, cores = sum(cpus), os.cpu_count() or 1
    print(
        f"CPU per agent per round: {total / len(cpus) / steps:.2f} ms; team total {total:.1f} ms"
        f" over {cores} cores: a round cannot be shorter than {total / cores / steps:.2f} ms"
    )
    if ns.profile:
        print(f"profiles: {out}/<robot>.prof (python -m pstats)")


if __name__ == "__main__":
    main()
