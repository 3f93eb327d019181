"""Issue 27's goals for a moving team, measured with real robots and printed (docs/orchestrator.md
"Moving runs, the goals").

    .venv/bin/python benchmarks/moving_goals.py [--part goals|rate|both] [--seeds 1 2 3]
        [--duration-s 60] [--sizes 20 50 100] [--rate-rounds 60]

``goals``: a 20-robot unit-square random geometric team (`orchestrator random --robots 20
--range 0.3 --seed S`), random waypoint at 0.003 units/s with 2 s pauses (the arena: the
start positions' bounding box), 500 ms rounds for ``--duration-s`` of the world's time
(`--duration-s 60`: 120 rounds), once with the flood and once with the shipped learned model
(``--learned``: ``--weights`` of each, default ``auto``; in windows of its T; no agreement
rounds). Per run:

- the link changes and the rounds disconnected (the world's timeline);
- *links seen*: robot-rounds whose logged ``neighbors`` differ from the world's for that
  round (a link change seen late by either end), and linked neighbours' states not heard in
  their round (``missing`` + ``late``);
- *flood exact*: over the settled rounds (the graph unchanged for D + 1 rounds, D its hop
  diameter: summary ``timeline.settled``), the robot-rounds whose estimate is not the round's
  true lambda_2 to 1e-9 (0 while disconnected); and the most rounds after a change before
  every robot was exact, against that change's D + 1;
- *learned tracking error*: the median over rounds of the robots' median estimate's error
  (relative; absolute while disconnected: summary ``timeline.error``);
- *logs*: robots whose log lacks a round record of some round or its final record.

``rate``: rounds per second (rounds / the summary's ``rounds_s``) of a moving and a static
team side by side, for each of ``--sizes`` robots (range sqrt(2.5 ln n / n) in the unit
square, seed 1, the classical estimator so that both run every round, ``--rate-rounds``
rounds at 10 ms). The moving team is the same random waypoint scaled to the short period
(0.15 units/s, 0.04 s pauses: the same distance per round as 0.003 units/s at 500 ms), so
each round's graph changes as in the goals run while the rounds go as fast as the machine
lets them.
"""

from __future__ import annotations

import argparse
import json
import math
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agent.world import Timeline  # noqa: E402
from orchestrator.generate import random_geometric  # noqa: E402
from orchestrator.options import AUTO  # noqa: E402
from orchestrator.results.tracking import diameter  # noqa: E402
from orchestrator.team import Team  # noqa: E402

GOAL_RANGE, GOAL_SPEED, GOAL_PAUSE_S, GOAL_PERIOD_MS = 0.3, 0.003, 2.0, 500.0
RATE_PERIOD_MS = 10.0
RATE_SPEED = GOAL_SPEED * GOAL_PERIOD_MS / RATE_PERIOD_MS
RATE_PAUSE_S = GOAL_PAUSE_S * RATE_PERIOD_MS / GOAL_PERIOD_MS


def _logs(summary: Any) -> dict[str, list[dict[str, Any]]]:
    out = {}
    for rid, r in summary.robots.items():
        recs = []
        for line in Path(r.log).read_text().splitlines():
            try:
                recs.append(json.loads(line))
            except ValueError:
                continue
        out[rid] = recs
    return out


def _neighbours(tl: Timeline, rid: str, r: int) -> list[str]:
    return sorted(b if a == rid else a for a, b in tl.links[r] if rid in (a, b))


def links_seen(tl: Timeline, logs: dict[str, list[dict]]) -> tuple[int, int, int]:
    """(robot-rounds whose neighbours differ from the world's, states of linked neighbours
    not heard in their round, robot-rounds checked)."""
    wrong = unheard = checked = 0
    for rid, recs in logs.items():
        for rec in recs:
            if rec.get("type") != "round":
                continue
            want = _neighbours(tl, rid, rec["round"])
            checked += 1
            wrong += rec.get("neighbors") != want
            unheard += len(set(want) - set(rec.get("heard") or []))
    return wrong, unheard, checked


def logs_complete(logs: dict[str, list[dict]], rounds: int) -> int:
    """Robots whose log lacks a round record of some round, or its final record."""
    bad = 0
    for recs in logs.values():
        got = {r["round"] for r in recs if r.get("type") == "round"}
        final = any(r.get("type") == "final" for r in recs)
        bad += not (got == set(range(rounds)) and final)
    return bad


def flood_exact(tl: Timeline, summary: Any, logs: dict[str, list[dict]]) -> dict[str, Any]:
    """Settled robot-rounds not exact, and each change's rounds to exact against D + 1."""
    rows = summary.timeline
    est = {
        rid: {r["round"]: r.get("estimate") for r in recs if r.get("type") == "round"}
        for rid, recs in logs.items()
    }

    def exact(r: int) -> bool:
        truth = rows.lambda2[r]
        return all(
            isinstance(e.get(r), int | float) and abs(e[r] - truth) <= 1e-9 for e in est.values()
        )

    settled = [r for r in rows.round if rows.settled[r]]
    off = sum(1 for r in settled if not exact(r))
    changes = [r for r in range(1, tl.rounds) if tl.gained[r] or tl.lost[r]]
    lags = []  # (rounds to exact, D + 1) for each change the graph then kept for D + 1 rounds
    for k, c in enumerate(changes):
        nxt = changes[k + 1] if k + 1 < len(changes) else tl.rounds
        d = diameter(tl.adjacency(c))
        if nxt - c < d + 1:
            continue
        first = next((r for r in range(c, nxt) if exact(r)), None)
        lags.append((None if first is None else first - c + 1, d + 1))
    late = [(a, b) for a, b in lags if a is None or a > b]
    return {"settled": len(settled), "settled_not_exact": off, "changes_kept": len(lags),
            "changes_late": len(late),
            "worst": max((a or 10**9) - b for a, b in lags) if lags else None}  # fmt: skip


def static_floor(tl: Timeline, weights_file: str, seed: int) -> tuple[float, float]:
    """The model's own error on each round's graph, as if that graph stood still (the batch
    form, agent/simulate.py: T rounds on it): the median over rounds of the robots' median
    local estimate's error, and of the agreed (team readout) estimate's error."""
    from agent.inputs import random_inputs
    from agent.model import NumpyGNN
    from agent.simulate import Heard, gnn_readouts
    from agent.weights import load_weights

    w = load_weights(weights_file)
    model, k = NumpyGNN(w), w.config.random_inputs
    rand = random_inputs(seed, tl.ids, k) if k else None
    local_err, team_err, seen = [], [], {}
    for r in range(tl.rounds):
        key = tl.links[r]
        if key not in seen:
            heard = Heard(tl.ids, tl.adjacency(r), seed=seed)
            local, agree = gnn_readouts(model, heard, w.config.steps, rand)
            team = float(model.to_estimate(float(np.mean(agree))))
            seen[key] = (float(np.median(np.asarray(model.to_estimate(local)))), team)
        med, team = seen[key]
        truth = float(tl.lambda2[r])
        local_err.append(abs(med - truth) / truth if truth > 0 else abs(med))
        team_err.append(abs(team - truth) / truth if truth > 0 else abs(team))
    return float(statistics.median(local_err)), float(statistics.median(team_err))


def goals(seed: int, duration_s: float, learned: list[str], radius: float = GOAL_RANGE) -> None:
    topo = random_geometric(20, radius, seed=seed)
    motion = dict(motion="waypoint", speed=GOAL_SPEED, pause_s=GOAL_PAUSE_S)
    for estimator in ("flood", *learned):
        weights = AUTO if estimator in ("flood", "auto") else estimator
        opts = dict(estimator="flood" if estimator == "flood" else "gnn", weights=weights,
                    period_ms=GOAL_PERIOD_MS, duration_s=duration_s, seed=seed, quiet=True,
                    agree_rounds=0)  # fmt: skip
        with tempfile.TemporaryDirectory() as tmp:
            team = Team(topo, runs_dir=tmp, **opts).move(**motion)
            tl = team.plan().timeline
            assert tl is not None
            t0 = time.monotonic()
            s = team.run(picture=False)
            wall = time.monotonic() - t0
            logs = _logs(s)
            wrong, unheard, checked = links_seen(tl, logs)
            track, rows = s.tracking, s.timeline
            assert track is not None and rows is not None
            errors = [e for e in rows.error if e is not None]
            name = Path(s.options["weights"]).name if s.weights else "flood"
            line = (
                f"range {radius:g} seed {seed} {name}: status {s.status}, {tl.rounds} rounds "
                f"in {wall:.1f} s, "
                f"{tl.changes} link changes, {tl.disconnected} rounds disconnected; "
                f"neighbours off the world's {wrong} of {checked} robot-rounds, linked states "
                f"not heard {unheard}; logs incomplete {logs_complete(logs, tl.rounds)}; "
                f"tracking error median {100 * statistics.median(errors):.1f} % over "
                f"{len(errors)} rounds (connected: median "
                f"{100 * (track.rel_error.median or 0):.1f} %, p90 "
                f"{100 * (track.rel_error.p90 or 0):.1f} %; disconnected |error| median "
                f"{track.disconnected_abs_error.median})"
            )
            if s.weights is not None:
                local, team_floor = static_floor(tl, str(s.options["weights"]), seed)
                line += (
                    f"; the model on each round's graph standing still: local median error "
                    f"{100 * local:.1f} %, agreed {100 * team_floor:.1f} %"
                )
            if estimator == "flood":
                f = flood_exact(tl, s, logs)
                line += (
                    f"; flood: {f['settled']} settled rounds, {f['settled_not_exact']} not "
                    f"exact; {f['changes_kept']} changes kept D + 1 rounds, "
                    f"{f['changes_late']} exact later than D + 1 (worst by {f['worst']})"
                )
            print(line, flush=True)


def rate(sizes: list[int], rounds: int, repeats: int) -> None:
    motion = dict(motion="waypoint", speed=RATE_SPEED, pause_s=RATE_PAUSE_S)
    for n in sizes:
        radius = math.sqrt(2.5 * math.log(n) / n)
        topo = random_geometric(n, radius, seed=1)
        opts = dict(estimator="classical", rounds=rounds, period_ms=RATE_PERIOD_MS, seed=1,
                    quiet=True, agree_rounds=0)  # fmt: skip
        figures: dict[str, list[float]] = {"static": [], "moving": []}
        changes = held = 0
        for _ in range(repeats):
            for name in ("static", "moving"):
                with tempfile.TemporaryDirectory() as tmp:
                    team = Team(topo, runs_dir=tmp, **opts)
                    if name == "moving":
                        tl = team.move(**motion).plan().timeline
                        assert tl is not None
                        changes, held = tl.changes, len(set().union(*map(set, tl.links)))
                    s = team.run(picture=False)
                    assert s.timings.rounds_s, s.status
                    figures[name].append(rounds / s.timings.rounds_s)
                    if s.status != "ok":
                        kinds = sorted({w.kind for w in s.warnings})
                        print(f"  {n} {name}: status {s.status} ({', '.join(kinds)})", flush=True)
        st, mv = statistics.median(figures["static"]), statistics.median(figures["moving"])
        print(
            f"rate {n} robots (range {radius:.3f}, {len(topo.links)} links at the start): "
            f"static {', '.join(f'{x:.1f}' for x in figures['static'])} rounds/s, moving "
            f"{', '.join(f'{x:.1f}' for x in figures['moving'])} rounds/s ({changes} link "
            f"changes, {held} links ever held); static / moving {st / mv:.2f}",
            flush=True,
        )


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--part", choices=("goals", "rate", "both"), default="both")
    p.add_argument("--seeds", type=int, nargs="+", default=[1])
    p.add_argument("--duration-s", type=float, default=60.0)
    p.add_argument("--range", type=float, default=GOAL_RANGE, help="the goals team's range")
    p.add_argument(
        "--learned",
        nargs="+",
        default=["auto"],
        help="the learned models' --weights (auto, or shipped names)",
    )
    p.add_argument("--sizes", type=int, nargs="+", default=[20, 50, 100])
    p.add_argument("--rate-rounds", type=int, default=60)
    p.add_argument("--repeats", type=int, default=2)
    ns = p.parse_args()
    if ns.part in ("goals", "both"):
        for seed in ns.seeds:
            goals(seed, ns.duration_s, ns.learned, ns.range)
    if ns.part in ("rate", "both"):
        rate(ns.sizes, ns.rate_rounds, ns.repeats)


if __name__ == "__main__":
    main()
