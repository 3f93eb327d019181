"""Where a round's time goes: every state's trip from its sender's put to its receiver's main
thread, for one team run.

    .venv/bin/python benchmarks/round_latency.py [--topology topologies/rgg10.json]
                                                 [--weights weights/local-T8.l2w] [--runs 1]

Runs the team through the orchestrator (TLS, no agreement rounds; a wrapped agent command
is exec'd, not forked)
with every agent wrapped so that it records, on the machine's one monotonic clock
(CLOCK_MONOTONIC is shared by all processes):

- ``send``: when it puts its state of round t (after its own computation of round t);
- ``reader``: when a neighbour's state reaches its reader thread (zenoh has delivered it);
- ``main``: when its main thread takes that state off the queue;
- ``done``: when its round t is complete (it holds every neighbour's state of round t).

Printed: medians and 90th percentiles of each leg (put -> reader: zenoh and the kernel on
both sides; reader -> main: the hand-over between the robot's threads), of a robot's own
computation between its rounds, and of the round as each robot sees it; and how much of a
round is spent waiting for the last neighbour's state to be put at all (the slowest sender),
as opposed to waiting for it to travel.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

WRAPPER = """
import json, sys, time
import msgpack
import agent.runtime as rt
from agent.__main__ import main
out = sys.argv.pop(1)
rid = sys.argv[sys.argv.index("--id") + 1]
events = []
R = rt.Robot
send, on_state, handle, exchange = R._send, rt.Link.on_state, R._handle, R._exchange
def timed_send(self, t, payload):
    events.append(("send", t, None, time.monotonic()))
    return send(self, t, payload)
def _round(payload):
    try:
        return int(msgpack.unpackb(payload, raw=False)["round"])
    except Exception:
        return -1
def timed_on_state(self, sample):
    now = time.monotonic()
    payload = sample.payload.to_bytes()
    events.append(("reader", _round(payload), str(sample.key_expr).rsplit("/", 1)[1], now))
    return on_state(self, sample)
def timed_handle(self, event):
    if event[0] == rt.STATE:
        events.append(("main", _round(event[2]), event[1].rsplit("/", 1)[1], time.monotonic()))
    return handle(self, event)
def timed_exchange(self, t, payload):
    got = exchange(self, t, payload)
    events.append(("done", t, None, time.monotonic()))
    return got
rt.Robot._send, rt.Link.on_state = timed_send, timed_on_state
rt.Robot._handle, rt.Robot._exchange = timed_handle, timed_exchange
try:
    code = main(sys.argv[1:])
finally:
    open(f"{out}/{rid}.events.json", "w").write(json.dumps(events))
sys.exit(code)
"""


def pct(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def show(name: str, xs: list[float]) -> None:
    print(
        f"  {name:44s} median {statistics.median(xs):7.2f} ms, p90 {pct(xs, 0.9):7.2f} ms"
        f" ({len(xs)} samples)"
    )


def one(ns: argparse.Namespace, out: Path) -> None:
    from orchestrator import Team

    wrapper = out / "wrapper.py"
    wrapper.write_text(WRAPPER)
    summary = Team.from_file(
        ns.topology,
        weights=ns.weights,
        runs_dir=str(out / "runs"),
        agent_command=(sys.executable, str(wrapper), str(out)),
        picture=False,
        progress=False,
        agree_rounds=0,
    ).run()
    ev = {f.name.split(".")[0]: json.loads(f.read_text()) for f in out.glob("*.events.json")}
    send = {(r, t): at for r, es in ev.items() for k, t, _, at in es if k == "send"}
    done = {(r, t): at for r, es in ev.items() for k, t, _, at in es if k == "done"}
    transit, handover, total, compute, rounds, wait_put, wait_trip = [], [], [], [], [], [], []
    for r, es in ev.items():
        reader = {(s, t): at for k, t, s, at in es if k == "reader"}
        for k, t, s, at in es:
            if k == "main" and (s, t) in send and (s, t) in reader:
                transit.append(1e3 * (reader[(s, t)] - send[(s, t)]))
                handover.append(1e3 * (at - reader[(s, t)]))
                total.append(1e3 * (at - send[(s, t)]))
        main = {(s, t): at for k, t, s, at in es if k == "main"}
        for k, t, _, at in es:
            if k != "done" or (r, t) not in send:
                continue
            rounds.append(1e3 * (at - send[(r, t)]))
            if (r, t + 1) in send:
                compute.append(1e3 * (send[(r, t + 1)] - at))
            # the neighbour whose state came last: when it was put, when it arrived
            last = [(main[(s, tt)], s) for (s, tt) in main if tt == t and main[(s, tt)] <= at]
            if last and (r, t - 1) in done:
                arrived, s = max(last)
                start = max(done[(r, t - 1)], send[(r, t)])
                if (s, t) in send:
                    wait_put.append(1e3 * max(0.0, send[(s, t)] - start))
                    wait_trip.append(1e3 * (arrived - max(send[(s, t)], start)))
    print(
        f"{ns.topology}: {len(ev)} robots, status {summary.status}, median round (logs) "
        f"{summary['timings']['round_median_ms']:.2f} ms"
    )
    show("put -> reader thread (zenoh, both sides)", transit)
    show("reader thread -> main thread (queue)", handover)
    show("put -> receiver's main thread", total)
    show("own put -> round complete", rounds)
    show("round complete -> next put (computation)", compute)
    show("waiting for the last sender to put", wait_put)
    show("... then for its state to arrive", wait_trip)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--topology", default="topologies/rgg10.json")
    p.add_argument("--weights", default="weights/local-T8.l2w")
    p.add_argument("--runs", type=int, default=1)
    ns = p.parse_args()
    for _ in range(ns.runs):
        with tempfile.TemporaryDirectory(prefix="round-latency-") as tmp:
            one(ns, Path(tmp))


if __name__ == "__main__":
    main()
