"""The flood of robots that act on slowly moving random geometric teams: rounds to exact, bytes.

    .venv/bin/python benchmarks/flood_acting.py [--robots 20 50] [--seeds 5] [--speed 0.01]

Each team: n robots uniform in a square of side R sqrt(n pi / 8) (about 8 neighbours each,
range R = 1), redrawn until connected; each robot moves at ``--speed`` x R a round in a
direction of its own (bouncing off the square's walls) for ``--move`` rounds, then stands
still for ``--still`` rounds; a team that is split at any round is redrawn. The batch
driver (agent/flood_acting.py, the code the robots run, every message encoded as on the
wire) runs it. Prints per team: the hop diameter D of the final graph, k such that every
robot holds the exact weighted lambda_2 and its own Fiedler component (to 1e-12) from the
end of round s + k on (s: the round of the last move; docs/protocol.md says k <= D), the
relative error of the robots' estimates against the current weighted lambda_2 while moving
(median, max), and the message sizes (bytes, mean and max over robots and rounds) while
moving and standing still.
"""

from __future__ import annotations

import argparse
import math
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # as the agent runs (agent/__main__.py)

import numpy as np  # noqa: E402
import scipy.sparse.csgraph

from agent import flood_acting, graphs, radio
from agent.flood import BUDGET_BYTES


def truth(pos: np.ndarray, radius: float) -> tuple[float, np.ndarray, np.ndarray]:
    """(lambda_2, Fiedler vector, adjacency) of the weighted unit-disk team at ``pos``."""
    adj = graphs.geometric_links(pos, radius)
    w = np.where(adj, radio.link_weight(radio.link_lengths(pos), radius), 0.0)
    value, vector = graphs.fiedler(w)
    return value, vector, adj


def path(n: int, rounds: int, move: int, speed: float, rng: np.random.Generator) -> np.ndarray:
    """[rounds, n, 2]: a connected team moving for ``move`` rounds, then still."""
    side = math.sqrt(n * math.pi / 8)
    while True:
        p = rng.random((n, 2)) * side
        angle = rng.random(n) * 2 * math.pi
        v = speed * np.stack([np.cos(angle), np.sin(angle)], axis=1)
        out = [p.copy()]
        for t in range(1, rounds):
            if t <= move:
                p = p + v
                bounce = (p < 0) | (p > side)
                v = np.where(bounce, -v, v)
                p = np.clip(p, 0, side)
            out.append(p.copy())
        if all(truth(q, 1.0)[0] > 0 for q in out):
            return np.array(out)


def measure(n: int, seed: int, ns: argparse.Namespace) -> dict[str, float]:
    """One team's numbers (module docstring)."""
    rounds = ns.move + ns.still
    pos = path(n, rounds, ns.move, ns.speed, np.random.default_rng([seed, n]))
    ids = [f"r{i:03d}" for i in range(n)]
    outs = flood_acting.run(ids, 1.0, pos, count_bytes=True)
    value, vector, adj = truth(pos[-1], 1.0)
    exact = [
        bool(np.all(np.abs(o.estimate - value) <= 1e-12))
        and bool(np.all(np.abs(o.fiedler - vector) <= 1e-12))
        for o in outs
    ]
    # the last new position is round ``move``'s (s): exact from the end of round s + after on
    first = next((k for k in range(ns.move, rounds) if all(exact[k:])), None)
    after = math.inf if first is None else first - ns.move
    diameter = int(scipy.sparse.csgraph.shortest_path(adj.astype(float), unweighted=True).max())
    warm = 2 * diameter  # leave the start-up flood out of the moving numbers
    err = []
    for o in outs[warm : ns.move]:
        now = truth(pos[o.t], 1.0)[0]
        err.append(np.abs(o.estimate - now) / now)
    moving = np.concatenate([o.msg_bytes for o in outs[warm : ns.move]])
    still = np.concatenate([o.msg_bytes for o in outs[ns.move + diameter + 2 :]])
    return {
        "D": diameter,
        "after": after,
        "err_med": float(np.median(np.concatenate(err))),
        "err_max": float(np.max(np.concatenate(err))),
        "move_mean": float(moving.mean()),
        "move_max": float(moving.max()),
        "still_mean": float(still.mean()),
        "still_max": float(still.max()),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--robots", type=int, nargs="+", default=[20, 50], help="team sizes")
    p.add_argument("--seeds", type=int, default=5, help="teams per size")
    p.add_argument("--speed", type=float, default=0.01, help="distance a round, x the range")
    p.add_argument("--move", type=int, default=60, help="rounds of motion")
    p.add_argument("--still", type=int, default=30, help="rounds standing still after it")
    ns = p.parse_args()
    print(f"speed {ns.speed} R/round, {ns.move} rounds moving, then {ns.still} still; "
          f"budget {BUDGET_BYTES} B/message")  # fmt: skip
    head = "robots seed  D  exact at s+k  rel.err moving (med, max)  bytes moving (mean, max)"
    print(head + "  bytes still (mean, max)")
    for n in ns.robots:
        for seed in range(ns.seeds):
            m = measure(n, seed, ns)
            print(
                f"{n:6d} {seed:4d} {m['D']:2.0f}  {m['after']:11.0f}  "
                f"{m['err_med']:10.2e} {m['err_max']:10.2e}     "
                f"{m['move_mean']:8.0f} {m['move_max']:8.0f}         "
                f"{m['still_mean']:8.0f} {m['still_max']:8.0f}"
            )


if __name__ == "__main__":
    main()
