"""What a robot that acts spends decoding its neighbours' flood messages, per message.

    .venv/bin/python benchmarks/wire_decode.py [--robots 50] [--degree 35] [--rounds 20]

A moving team's robots re-originate their records every round, so in round r every
neighbour's flood message carries the same ``--robots`` new records (sequence r, ``--degree``
links each, a position), each in its own order. Each round, ``--degree`` such messages are
decoded (agent/wire.py `decode`, as the inbox does); printed: the mean time per message, the
msgpack unpack alone, and, with the record cache cleared before every message (what every
message costs whose records are new), the same decode: side by side in one run.
"""

from __future__ import annotations

import argparse
import random
import sys
import time
from pathlib import Path

import msgpack

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from agent import wire  # noqa: E402


def messages(robots: int, degree: int, rounds: int, seed: int) -> list[list[bytes]]:
    """Per round, ``degree`` encoded flood messages sharing that round's records."""
    rng = random.Random(seed)
    ids = [str(i) for i in range(robots)]
    out = []
    for r in range(rounds):
        records = [
            wire.Record(o, r, frozenset(rng.sample([i for i in ids if i != o], degree)),
                        (rng.uniform(0, 5), rng.uniform(0, 5)))
            for o in ids
        ]  # fmt: skip
        batch = []
        for k in range(degree):
            mine = records[:]
            rng.shuffle(mine)
            acks = {i: r for i in ids[:degree] if i != ids[k]}
            f = wire.Flood("run1", ids[k], r, tuple(mine), 0, robots, acks, False, (1.0, 2.0), 0.1)
            batch.append(wire.encode(f))
        out.append(batch)
    return out


def timed(rounds: list[list[bytes]], clear: bool) -> float:
    """Mean ms per message of `wire.decode` over every round's messages."""
    n, t0 = 0, time.perf_counter()
    for batch in rounds:
        for payload in batch:
            if clear:
                wire.clear_record_cache()
            wire.decode(payload, run="run1")
            n += 1
    return 1e3 * (time.perf_counter() - t0) / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--robots", type=int, default=50)
    ap.add_argument("--degree", type=int, default=35)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    rounds = messages(args.robots, args.degree, args.rounds, args.seed)
    size = sum(len(p) for b in rounds for p in b) / sum(len(b) for b in rounds)
    t0 = time.perf_counter()
    for batch in rounds:
        for payload in batch:
            msgpack.unpackb(payload, raw=False)
    unpack = 1e3 * (time.perf_counter() - t0) / sum(len(b) for b in rounds)
    cold = timed(rounds, clear=True)
    warm = timed(rounds, clear=False)
    print(f"{args.robots} records of {args.degree} links a message, {size:.0f} bytes")
    print(f"msgpack unpack alone      {unpack:.3f} ms a message")
    print(f"decode, records all new   {cold:.3f} ms a message")
    print(f"decode, as a round goes   {warm:.3f} ms a message (records relayed by every neighbour)")


if __name__ == "__main__":
    main()
