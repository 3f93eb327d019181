"""One robot's start-up time to ready, its memory, and the compute time of one round.

    .venv/bin/python benchmarks/bench_agent.py                  # hidden size 100, T = 8
    .venv/bin/python benchmarks/bench_agent.py --repeats 10 --neighbors 4

Targets (issue 4): ready in under 0.3 s, RSS under 40 MB, compute under 0.1 ms per round at
hidden size 100. Measured with real ``python -m agent`` processes on loopback:

  ready    wall time from spawning the process to its ``ready`` record (the record's own
           timestamp): interpreter, imports, weights, session, declarations and, with one
           neighbour already up, the liveliness barrier;
  memory   /proc of an agent that is ready and waiting for the start signal: RSS, and the
           part of it that is this process's own (private dirty; the rest is clean file
           pages such as zenoh's and numpy's code, shared by every agent on the host);
  compute  agent.algorithms.gnn_step (message, sum, GRU) in this process, median of many calls,
           and the agent's own per-round ``compute_ms`` from a real two-robot run.

Weights are random (made with agent.weights.write_weights): no torch needed.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the agent runs

import numpy as np  # noqa: E402

from agent.algorithms import gnn_step as step  # noqa: E402
from agent.model import NumpyGNN  # noqa: E402
from agent.weights import ModelConfig, load_weights, write_weights  # noqa: E402

REPO = Path(__file__).resolve().parents[1]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def make_weights(path: Path, hidden: int, steps: int) -> Path:
    cfg = ModelConfig(hidden_size=hidden, steps=steps, readout_hidden=100)
    rng = np.random.default_rng(0)
    tensors = {k: rng.normal(0, 0.1, s) for k, s in cfg.tensor_shapes().items()}
    return write_weights(path, cfg, tensors, {"source": "benchmarks/bench_agent.py"})


def records(log: Path) -> list[dict]:
    try:
        return [json.loads(line) for line in log.read_text().splitlines()]
    except (OSError, json.JSONDecodeError):
        return []


def wait_for(log: Path, kind: str, proc: subprocess.Popen, timeout: float = 60) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        for r in records(log):
            if r["type"] == kind:
                return r
        if proc.poll() is not None:
            sys.exit(f"agent exited with {proc.returncode} before its {kind!r} record")
        time.sleep(0.001)
    sys.exit(f"timed out waiting for the agent's {kind!r} record")


def spawn(tmp: Path, rid: str, neighbors: str, weights: Path, port: int, *extra: str):
    log = tmp / f"{rid}-{time.monotonic_ns()}.jsonl"
    argv = [sys.executable, "-m", "agent", "--id", rid, "--neighbors", neighbors]
    argv += ["--weights", str(weights), "--run-id", "bench", "--log", str(log)]
    argv += ["-l", f"tcp/127.0.0.1:{port}", "--ready-timeout-s", "60", *extra]
    t0 = time.time()
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL)
    return proc, log, t0


def end(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(30)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait()


def memory(pid: int) -> dict[str, int]:
    out = {}
    for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines()[1:]:
        name, value = line.split(":", 1)
        out[name] = int(value.split()[0])
    return out


def bench_ready(tmp: Path, weights: Path, repeats: int) -> None:
    alone, paired, mem = [], [], []
    for _ in range(repeats):
        proc, log, t0 = spawn(tmp, "a", "", weights, free_port())
        try:
            alone.append(wait_for(log, "ready", proc)["time"] - t0)
            mem.append(memory(proc.pid))
        finally:
            end(proc)
        pb = free_port()
        peer, log_b, _ = spawn(tmp, "b", "a", weights, pb)
        try:
            wait_for(log_b, "joined", peer)  # b is on zenoh, waiting for a
            proc, log, t0 = spawn(tmp, "a", "b", weights, free_port(), "-e", f"tcp/127.0.0.1:{pb}")
            try:
                paired.append(wait_for(log, "ready", proc)["time"] - t0)
            finally:
                end(proc)
        finally:
            end(peer)
    med = statistics.median
    print(f"ready, no neighbours          median {med(alone):.3f} s  min {min(alone):.3f} s")
    print(f"ready, one neighbour up       median {med(paired):.3f} s  min {min(paired):.3f} s")
    print("  target: < 0.3 s")
    rss = [m["Rss"] / 1024 for m in mem]
    pss = [m["Pss"] / 1024 for m in mem]
    own = [m["Private_Dirty"] / 1024 for m in mem]
    print(f"RSS when ready                median {med(rss):.1f} MB  (target < 40 MB)")
    print(f"  of which private dirty      median {med(own):.1f} MB; PSS {med(pss):.1f} MB")


def bench_compute(weights: Path, neighbors: int) -> None:
    model = NumpyGNN(load_weights(weights))
    rng = np.random.default_rng(1)
    heard = {f"n{i}": rng.normal(size=model.hidden_size) for i in range(neighbors)}
    h = model.initial_state(float(neighbors))
    for _ in range(200):
        step(model, h, heard)
    times = []
    for _ in range(20000):
        t = time.perf_counter()
        step(model, h, heard)
        times.append(time.perf_counter() - t)
    us = 1e6 * statistics.median(times)
    print(
        f"compute of one round (hidden {model.hidden_size}, {neighbors} neighbours), "
        f"in process   median {us:.1f} us  p90 {1e6 * float(np.percentile(times, 90)):.1f} us"
    )


def bench_in_agent(tmp: Path, weights: Path) -> None:
    pa, pb = free_port(), free_port()
    a, log_a, _ = spawn(tmp, "a", "b", weights, pa, "--autostart")
    b, log_b, _ = spawn(tmp, "b", "a", weights, pb, "--autostart", "-e", f"tcp/127.0.0.1:{pa}")
    try:
        for proc in (a, b):
            proc.wait(120)
    finally:
        end(a)
        end(b)
    ms = [r["compute_ms"] for log in (log_a, log_b) for r in records(log) if r["type"] == "round"]
    print(
        f"compute of one round, logged by two agents (1 neighbour, cold caches)   "
        f"median {1e3 * statistics.median(ms):.1f} us over {len(ms)} rounds"
    )
    print("  target: < 100 us")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--hidden", type=int, default=100)
    p.add_argument("--steps", type=int, default=8)
    p.add_argument("--repeats", type=int, default=5)
    p.add_argument("--neighbors", type=int, default=4)
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        weights = make_weights(tmp / "bench.l2w", args.hidden, args.steps)
        print(f"python {sys.version.split()[0]}, {os.cpu_count()} cpus, load {os.getloadavg()}")
        bench_ready(tmp, weights, args.repeats)
        bench_compute(weights, args.neighbors)
        bench_in_agent(tmp, weights)


if __name__ == "__main__":
    main()
