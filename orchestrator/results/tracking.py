"""A moving run scored round by round: summary.json's ``timeline`` and ``tracking``.

The world (orchestrator/moving.py) knows every round's graph; the robots' logs say what each
robot estimated in every round. A robot *holds* at round r its latest estimate that is its
answer: a round record's ``estimate`` that is not ``partial`` (a learned model's windows:
the last round of each window, held through the next), or an agreement round's ``agreed``;
it holds nothing before its first one, and nothing after its log ends (a killed robot). For
each round:

* the truth is lambda_2 of the round's graph over the robots still running (a robot killed
  leaves the graph from the first round it did not complete); 0 when that graph is
  disconnected;
* ``median`` is the median of the values held, ``agreed`` the value when every robot that
  logged the round holds the same one (to 1e-9, relative), ``error`` the median's error:
  |median - truth| / truth, or |median| while the team is disconnected (the truth is 0);
* ``settled``: the graph has been the same for at least D + 1 rounds (D: the largest hop
  distance within a component), the time the flood needs to be exact after a change.

`Tracking` sums the rounds up: the relative error (median, 90th percentile, largest) over
connected rounds with an estimate, the same over settled rounds, the absolute error over
disconnected rounds, the agreed values' error, and the share of connected rounds within 10 %.
"""

from __future__ import annotations

import statistics
from collections.abc import Mapping, Sequence

import numpy as np

from agent.bounds import hop_distances
from agent.graphs import lambda2
from agent.world import Timeline
from orchestrator.results import summary as sm
from orchestrator.results.report import LogStats

#: a round's values are "the same" (``agreed``) within this relative spread
AGREE_TOL = 1e-9


def held(stats: LogStats, rounds: int) -> list[float | None]:
    """What one robot holds in each of ``rounds`` rounds (module docstring)."""
    out: list[float | None] = []
    value: float | None = None
    for t in range(rounds):
        if t >= stats.rounds_completed:
            out.append(None)
            continue
        if t in stats.estimates and t not in stats.partial:
            value = stats.estimates[t]
        elif t in stats.agreed:
            value = stats.agreed[t]
        out.append(value)
    return out


def diameter(adj: np.ndarray) -> int:
    """The largest hop distance between two robots of one component (0 for no link)."""
    return int(hop_distances(adj).max())


def truths(tl: Timeline, gone_from: Mapping[str, int]) -> np.ndarray:
    """Every round's true lambda_2 over the robots still running (module docstring)."""
    if not gone_from:
        return np.asarray(tl.lambda2, dtype=float)
    out = np.empty(tl.rounds)
    for r in range(tl.rounds):
        keep = [k for k, rid in enumerate(tl.ids) if gone_from.get(rid, tl.rounds) > r]
        adj = tl.adjacency(r)[np.ix_(keep, keep)]
        out[r] = lambda2(adj) if len(keep) > 1 else 0.0
    return out


def settled(tl: Timeline) -> list[bool]:
    """Per round: the graph unchanged for at least D + 1 rounds, this round included."""
    out, since, d = [], 0, 0
    for r in range(tl.rounds):
        if r == 0 or tl.gained[r] or tl.lost[r]:
            since, d = r, diameter(tl.adjacency(r))
        out.append(r - since + 1 >= d + 1)
    return out


def _spread(values: Sequence[float]) -> sm.Spread:
    if not values:
        return sm.Spread(None, None, None)
    return sm.Spread(
        float(statistics.median(values)), float(np.percentile(values, 90)), float(max(values))
    )


def _agreed(values: Sequence[float | None]) -> float | None:
    """The value every robot holds, when all hold one and it is the same."""
    if not values or any(v is None for v in values):
        return None
    vals = [float(v) for v in values if v is not None]
    lo, hi = min(vals), max(vals)
    return vals[0] if hi - lo <= AGREE_TOL * max(1.0, abs(hi)) else None


def _error(value: float | None, truth: float) -> float | None:
    if value is None:
        return None
    return abs(value - truth) / truth if truth > 0 else abs(value)


def timeline(
    tl: Timeline,
    stats: Mapping[str, LogStats],
    gone_from: Mapping[str, int],
    interval: tuple[float, float] | None = None,
) -> sm.TimelineInfo:
    """The summary's ``timeline`` (module docstring); ``interval``: the run's agreed interval,
    given on its last round."""
    n = tl.rounds
    per_robot = {rid: held(stats[rid], n) for rid in tl.ids if rid in stats}
    truth, calm = truths(tl, gone_from), settled(tl)
    medians, agreed, count = [], [], []
    for r in range(n):
        logged = [vals[r] for rid, vals in per_robot.items() if stats[rid].rounds_completed > r]
        values = [v for v in logged if v is not None]
        medians.append(float(statistics.median(values)) if values else None)
        agreed.append(_agreed(logged))
        count.append(len(values))
    lo: list[float | None] = [None] * n
    hi: list[float | None] = [None] * n
    if interval is not None and n:
        lo[-1], hi[-1] = float(interval[0]), float(interval[1])
    return sm.TimelineInfo(
        round=tuple(range(n)),
        t_s=tuple(round(tl.time(r), 6) for r in range(n)),
        links=tuple(len(links) for links in tl.links),
        lambda2=tuple(float(x) for x in truth),
        connected=tuple(bool(x > 0) for x in truth),
        settled=tuple(calm),
        robots=tuple(count),
        median=tuple(medians),
        agreed=tuple(agreed),
        lo=tuple(lo),
        hi=tuple(hi),
        error=tuple(_error(m, float(t)) for m, t in zip(medians, truth, strict=True)),
    )


def tracking(tl: Timeline, rows: sm.TimelineInfo) -> sm.Tracking:
    """The summary's ``tracking`` from its ``timeline`` (module docstring)."""
    on = [r for r in rows.round if rows.connected[r]]
    off = [r for r in rows.round if not rows.connected[r]]
    scored = [rows.error[r] for r in on if rows.error[r] is not None]
    rel = [float(e) for e in scored if e is not None]
    calm = [float(e) for r in on if rows.settled[r] and (e := rows.error[r]) is not None]
    dark = [float(e) for r in off if (e := rows.error[r]) is not None]
    agreed = [
        float(e)
        for r in on
        if (a := rows.agreed[r]) is not None and (e := _error(a, rows.lambda2[r])) is not None
    ]
    return sm.Tracking(
        rounds=len(rows.round),
        changes=tl.changes,
        connected_rounds=len(on),
        disconnected_rounds=len(off),
        scored_rounds=len(rel) + len(dark),
        rel_error=_spread(rel),
        settled_rounds=sum(1 for r in on if rows.settled[r]),
        settled_rel_error=_spread(calm),
        disconnected_abs_error=_spread(dark),
        agreed_rel_error=_spread(agreed),
        within_10pct=(sum(1 for e in rel if e <= 0.10) / len(rel)) if rel else None,
    )


def mission_lines(mi: sm.MissionInfo | None) -> list[str]:
    """A team that acts: its mission's outcome (orchestrator/acting.py)."""
    if mi is None:
        return []
    goal = "never" if mi.goal_time_s is None else f"at {mi.goal_time_s:g} s"
    modes = ", ".join(f"{k} {v}" for k, v in mi.modes.items())
    return [
        f"mission {mi.name} ({mi.robots} robots, range {mi.range:g}, speed {mi.speed:g}), "
        f"controller {mi.controller}: connected {100 * mi.connected:.0f} % of the rounds "
        f"(longest split {mi.longest_disconnected} rounds), min lambda_2 {mi.min_lambda2:.4f} "
        f"(weighted {mi.min_weighted_lambda2:.4f}); all at their goals {goal}, "
        f"{100 * mi.reached:.0f} % reached; paths mean {mi.path_mean:.3g}, max "
        f"{mi.path_max:.3g}; robot-rounds by mode: {modes}"
    ]


def report_lines(summary: sm.RunSummary) -> list[str]:
    """The report's lines on a moving run: the motion, then how the estimate tracked."""
    m, tr, rows = summary.motion, summary.tracking, summary.timeline
    if (m is None and summary.mission is None) or tr is None or rows is None:
        return []
    period = rows.t_s[1] - rows.t_s[0] if len(rows.t_s) > 1 else 0.0
    how = m.motion if m is not None else "acting"
    lines = mission_lines(summary.mission) + [
        f"moving ({how}): {tr.rounds} rounds of {1e3 * period:g} ms, {tr.changes} link "
        f"changes, {tr.disconnected_rounds} rounds disconnected"
        + (" (true lambda_2 0 in them)" if tr.disconnected_rounds else "")
    ]

    def pct(s: sm.Spread) -> str:
        if s.median is None or s.p90 is None or s.max is None:
            return "no estimate"
        return f"median {100 * s.median:.1f} %, p90 {100 * s.p90:.1f} %, max {100 * s.max:.1f} %"

    line = (
        f"tracking (the robots' median estimate per round against that round's truth): "
        f"{tr.connected_rounds} connected rounds {pct(tr.rel_error)}"
    )
    if tr.within_10pct is not None:
        line += f", {100 * tr.within_10pct:.0f} % of them within 10 %"
    calm = pct(tr.settled_rel_error)
    line += f"; {tr.settled_rounds} settled (graph unchanged D + 1 rounds) {calm}"
    lines.append(line)
    dark = tr.disconnected_abs_error
    if tr.disconnected_rounds:
        lines.append(
            f"disconnected rounds: {tr.disconnected_rounds}, absolute error of the median "
            + (
                "no estimate"
                if dark.median is None
                else f"median {dark.median:.4f}, max {dark.max:.4f}"
            )
        )
    lines.append("timeline (round: true lambda_2 / median estimate): " + _sample(rows))
    return lines


def _sample(rows: sm.TimelineInfo, shown: int = 8) -> str:
    """About ``shown`` rounds spread over the run, the last one included."""
    n = len(rows.round)
    picks = sorted({round(k * (n - 1) / max(1, shown - 1)) for k in range(shown)}) if n else []

    def cell(r: int) -> str:
        m = rows.median[r]
        est = "-" if m is None else f"{m:.3f}"
        return f"{r}: {rows.lambda2[r]:.3f}/{est}" + ("" if rows.connected[r] else " (split)")

    return ", ".join(cell(r) for r in picks)
