"""The flood estimator's messages on a big team: the largest message and the most bytes a
robot receives in one round, from the batch form (the code the robots run).

    .venv/bin/python benchmarks/flood_messages.py [--robots 1000] [--family rgg-square]

One team of agent/formations.py (seed ``--seed``); every message encoded as on the wire
(agent/wire.py). Prints the rounds until every robot is exact and until the last stops, the
largest message against the wire's MAX_MESSAGE_BYTES, the most bytes one robot received in
one round against the runtime's MAX_QUEUED_BYTES (what may wait in its queue), and each
robot's bytes sent over the run (median, max). A 1,000-robot team takes minutes.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from agent import flood, formations
from agent.link import MAX_QUEUED_BYTES
from agent.wire import MAX_MESSAGE_BYTES, encode


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, default=1000)
    p.add_argument("--family", default="rgg-square", choices=formations.FAMILIES)
    p.add_argument("--seed", type=int, default=7)
    ns = p.parse_args()
    adj, _ = formations.draw(ns.family, ns.robots, np.random.default_rng([ns.seed, ns.robots]))
    n = len(adj)
    ids = [f"r{i}" for i in range(n)]
    nbrs = {r: [ids[int(j)] for j in np.nonzero(adj[k])[0]] for k, r in enumerate(ids)}
    robots = {r: flood.LinkState(r, nbrs[r]) for r in ids}
    t0 = time.perf_counter()
    stopped: set[str] = set()
    biggest = inbound = 0
    sent = dict.fromkeys(ids, 0)
    exact_at = last = None
    for t in range(4 * n):
        live = [r for r in ids if r not in stopped]
        if not live:
            break
        msgs = {r: robots[r].message("m", t, final=robots[r].quiet()) for r in live}
        size = {r: len(encode(m)) for r, m in msgs.items()}
        for r in live:
            sent[r] += size[r]
        biggest = max(biggest, *size.values())
        for r in live:
            if msgs[r].final:
                stopped.add(r)
                continue
            got = {s: msgs[s] for s in nbrs[r] if s in msgs}
            inbound = max(inbound, sum(size[s] for s in got))
            robots[r].step(t, got, (), [s for s in nbrs[r] if s in stopped])
        if exact_at is None and all(s.closed for s in robots.values()):
            exact_at = t + 1
        last = t + 1
        print(f"round {t}: {len(live)} robots going, {time.perf_counter() - t0:.0f} s", flush=True)
    vals = sorted(sent.values())
    print(
        f"\n{ns.family}, {n} robots, {int(adj.sum()) // 2} links: every robot exact after "
        f"{exact_at} rounds, the last stopped after {last}\n"
        f"largest message {biggest} bytes (wire limit {MAX_MESSAGE_BYTES}); most bytes one "
        f"robot received in a round {inbound} (queue limit {MAX_QUEUED_BYTES})\n"
        f"bytes sent per robot over the run: median {vals[len(vals) // 2]}, max {vals[-1]}; "
        f"{time.perf_counter() - t0:.0f} s"
    )


if __name__ == "__main__":
    main()
