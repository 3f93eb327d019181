"""How good a run's answer is: what each robot is scored against, and the run's warnings.

**Scoring.** A robot is scored against the lambda_2 of the team it ended up in: the original
topology when no robot was lost and no cut is still on at the end; otherwise its *group*, the
connected component holding it once the lost robots (killed, crashed, ...) are removed and
the links cut by a partition or a link-down still on at the end are taken out. A robot alone
in its group has lambda_2 0 and no relative error (there is nothing to divide by).

**Warnings.** Each is computed from what the run knows without the true lambda_2 (a
deployed team would not know it): the envelope of the weights file (size, degree), the
robots' agreed values, the width of the error bars (agent/interval.py), the flood
estimator's own closure, and the states that did not arrive in time. (A team wider than the
model's T hops is no warning of its own: the shipped general model is 1-10 % off on lattices,
platoons, lines and rings of 50-100 robots, 14-98 hops across, docs/trust.md; the robots'
hop coverage goes into their error bars instead.) `warnings` returns them
as ``{"kind", "message", "robots"}``; the report prints each once.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agent.bounds import cut, team_bound
from agent.interval import relative_width
from orchestrator.faults import Drop, Fault
from orchestrator.topology import Topology, _components

#: an interval whose half-width, relative to its estimate, is above this is a warning
INTERVAL_BOUND = 0.25
#: an agreed estimate above (1 + BOUND_MARGIN) x its group's proven upper bound on lambda_2
#: (agent/bounds.py) is a warning: it is then at least BOUND_MARGIN too high, for certain
BOUND_MARGIN = 0.10
#: agreed values further apart than this are a warning (the agreement is exact: bit for bit)
AGREE_SPREAD = 1e-9
#: states that arrived late (not dropped by a fault, not from a dead robot) above this share
#: of all the states a run's robots waited for are a warning
LATE_SHARE = 0.01


#: a clocked round (--period-ms) shorter than ROUND_MS_PER_ROBOT x robots (at least
#: ROUND_MS_MIN) is a warning before spawning: measured on this repository's 2-core machine
#: (docs/orchestrator.md, "How long a round takes")
ROUND_MS_PER_ROBOT = 4.0
ROUND_MS_MIN = 10.0


@dataclass(frozen=True)
class Missed:
    """States robots waited for from a live neighbour and did not get in time (their logs'
    ``late``) in a run whose faults cannot explain them (no fault but agent-side drops, which
    are never late): ``states`` in all, at ``robots`` robots."""

    states: int
    robots: int


def missed(stats: Mapping[str, Any], faults: Sequence[Fault]) -> Missed:
    """The run's `Missed`; ``stats``: each robot's report.LogStats. A run with a kill, stall,
    delay, partition or link fault misses none here: its late states are the faults' (the
    ``late`` warning still counts them)."""
    if any(not isinstance(f, Drop) for f in faults):
        return Missed(0, 0)
    late = [st.late for st in stats.values() if st.late]
    return Missed(sum(late), len(late))


def round_ms_needed(team_size: int) -> float:
    """The shortest --period-ms a round of this team is measured to fit (ROUND_MS_PER_ROBOT)."""
    return max(ROUND_MS_MIN, ROUND_MS_PER_ROBOT * team_size)


def period_check(topology: Topology, period_ms: float, estimator: str = "gnn") -> str | None:
    """The warning for a --period-ms too short for a round of this team, or None (no period,
    or long enough)."""
    need = round_ms_needed(len(topology))
    if not period_ms or period_ms >= need:
        return None
    return (
        f"--period-ms {period_ms:g} is shorter than a round of {len(topology)} robots takes "
        f"here (about {need:g} ms: {ROUND_MS_PER_ROBOT:g} ms per robot, docs/orchestrator.md): "
        f"robots will miss states; use --period-ms {need:g} or more"
    )


@dataclass(frozen=True)
class Group:
    """Robots that ended up connected to each other, their lambda_2, and the upper bound on
    it that hop levels and degrees prove (agent/bounds.py; None for a group of one)."""

    robots: tuple[str, ...]
    lambda2: float
    upper_bound: float | None = None


def upper_bound(ids: Sequence[str], links: Sequence[tuple[str, str]]) -> float | None:
    """agent/bounds.py `team_bound` of the connected graph on ``ids`` with these links (None
    for fewer than two robots)."""
    index = {r: k for k, r in enumerate(ids)}
    adj = np.zeros((len(ids), len(ids)), dtype=bool)
    for a, b in links:
        adj[index[a], index[b]] = adj[index[b], index[a]] = True
    bound = team_bound(adj)
    return bound if np.isfinite(bound) else None


def _cut_at_end(faults: Sequence[Fault], topology: Topology) -> set[frozenset[str]]:
    """Links a fault (a partition, a link-down) still cuts at the end of the run."""
    return set().union(*(f.cut_at_end(topology) for f in faults))


def groups(
    topology: Topology, lost: Sequence[str], faults: Sequence[Fault]
) -> tuple[list[Group], str | None]:
    """The groups robots are scored against, and why they are not the whole team (None when
    they are: one group, the original topology)."""
    gone = set(lost)
    cut = _cut_at_end(faults, topology)
    if not gone and not cut:
        bound = upper_bound(topology.ids, topology.links)
        return [Group(topology.ids, topology.lambda2(), bound)], None
    ids = tuple(r for r in topology.ids if r not in gone)
    links = [lk for lk in topology.links if not gone & set(lk) and frozenset(lk) not in cut]
    out = []
    for comp in _components(ids, links):
        members = set(comp)
        sub = [lk for lk in links if lk[0] in members]
        value = topology.group_lambda2(comp, sub)
        out.append(Group(tuple(comp), value, upper_bound(comp, sub)))
    why = []
    if gone:
        why.append(f"robot(s) {', '.join(sorted(gone))} lost")
    if cut:
        why.append(f"{len(cut)} link(s) still cut at the end")
    return out, "; ".join(why)


def score(robots: Mapping[str, dict[str, Any]], scored: Sequence[Group]) -> None:
    """Fill each robot's ``truth``, ``error`` and ``rel_error`` (None without an estimate, or
    with a truth of 0); a lost robot is scored against nothing."""
    truth = {r: g.lambda2 for g in scored for r in g.robots}
    for rid, r in robots.items():
        t, est = truth.get(rid), r.get("estimate")
        r["truth"] = t
        r["error"] = None if t is None or est is None else est - t
        r["rel_error"] = None if r["error"] is None or not t else abs(r["error"]) / t
        agreed = r.get("agreed")
        r["agreed_error"] = None if t is None or agreed is None else agreed - t
        r["agreed_rel_error"] = (
            None if r["agreed_error"] is None or not t else (abs(r["agreed_error"]) / t)
        )


def spread_stats(values: Sequence[float | None]) -> dict[str, float | None]:
    """Median, 90th percentile and largest of the values that are not None."""
    vals = np.array([v for v in values if v is not None], dtype=np.float64)
    if not vals.size:
        return {"median": None, "p90": None, "max": None}
    return {
        "median": float(np.median(vals)),
        "p90": float(np.percentile(vals, 90)),
        "max": float(vals.max()),
    }


def _short(ids: Sequence[str], limit: int = 8) -> str:
    ids = list(ids)
    return ", ".join(ids[:limit]) + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


def _is_num(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def intervals(
    robots: Mapping[str, dict[str, Any]],
    finals: Mapping[str, Mapping[str, Any]],
    bound: float | None = None,
) -> dict[str, Any]:
    """Fill each robot's ``interval`` and ``agreed_interval`` (its final record's; None without
    one) and ``covered`` / ``agreed_covered`` (whether the interval holds its ``truth``); the
    run's ``level``, the agreed interval most robots hold (``agreed``; its upper end cut at
    ``bound``, the team's proven upper bound on lambda_2, where the bound falls inside it:
    ``cut_at_bound``, agent/bounds.py `cut`), its relative half-width before the cut, and the
    local intervals' median relative half-width and coverage."""
    widths, covers, agreed_all = [], [], []
    for rid, r in robots.items():
        f = finals.get(rid) or {}
        for key in ("interval", "agreed_interval"):
            raw = f.get(key)
            if isinstance(raw, list) and len(raw) == 2 and all(_is_num(x) for x in raw):
                r[key] = [float(raw[0]), float(raw[1])]
            else:
                r[key] = None
        truth = r.get("truth")
        for key, cover in (("interval", "covered"), ("agreed_interval", "agreed_covered")):
            iv = r[key]
            r[cover] = None if iv is None or truth is None else bool(iv[0] <= truth <= iv[1])
        if r["interval"] is not None and r.get("estimate") is not None:
            widths.append(relative_width(tuple(r["interval"]), r["estimate"]))
            if r["covered"] is not None:
                covers.append(r["covered"])
        if r["agreed_interval"] is not None and r.get("agreed") is not None:
            agreed_all.append((tuple(r["agreed_interval"]), r["agreed"]))
    agreed = width = None
    was_cut = False
    if agreed_all:
        values, counts = np.unique([a for a, _ in agreed_all], axis=0, return_counts=True)
        agreed = [float(x) for x in values[int(np.argmax(counts))]]
        est = next(e for a, e in agreed_all if list(a) == agreed)
        # the width is the calibration's, before the cut: the interval warning measures how
        # far off the model was on teams like this (the cut narrows overestimates' bars most,
        # and with them the warning: docs/trust.md)
        width = relative_width((agreed[0], agreed[1]), est)
        if bound is not None:
            lo, hi = cut((agreed[0], agreed[1]), bound)
            was_cut = hi != agreed[1]
            agreed = [lo, hi]
    return {
        "agreed": agreed,
        "cut_at_bound": was_cut,
        "agreed_rel_halfwidth": width,
        "local_rel_halfwidth_median": float(np.median(widths)) if widths else None,
        "local_coverage": float(np.mean(covers)) if covers else None,
    }


def warnings(
    *,
    envelope_reasons: Sequence[str],
    intervals: Mapping[str, Any] | None = None,
    robots: Mapping[str, Mapping[str, Any]],
    finals: Mapping[str, Mapping[str, Any]],
    waited: int,
    late: int,
    faults: Sequence[Fault],
    estimator: str,
    steps: int,
    team_size: int,
    missed: Missed | None = None,
    period: str | None = None,
    period_ms: float = 0.0,
    scored: Sequence[Group] = (),
) -> list[dict[str, Any]]:
    """The run's warnings (module docstring), in this order: period, envelope, interval,
    bound, agreement, not-closed and split (the flood estimator), missed or else late.
    ``waited``: the states the robots waited for in all, ``late``: how many of them did not
    arrive in time; ``steps``: the model's T; ``missed``: the states no fault explains
    (`missed`); ``period``: `period_check`'s line; ``period_ms``: the run's --period-ms (0:
    none); ``scored``: the groups the robots are scored against (`groups`), with their
    bounds."""
    kinds = sorted({f.kind for f in faults})
    found = [
        None if period is None else _warning("period", period),
        _envelope_warning(envelope_reasons),
        _interval_warning(intervals or {}),
        None if estimator == "flood" else _bound_warning(robots, scored),
        _agreement_warning(robots, kinds),
    ]
    if estimator == "flood":
        done = {rid: f for rid, f in finals.items() if f.get("status") == "done"}
        found += [_not_closed_warning(done), _split_warning(done, kinds)]
    if missed is not None and missed.states:
        found.append(_missed_warning(missed, waited, team_size, period_ms))
    else:
        found.append(_late_warning(waited, late))
    return [w for w in found if w is not None]


def _warning(kind: str, message: str, robots: Sequence[str] = ()) -> dict[str, Any]:
    return {"kind": kind, "message": message, "robots": list(robots)}


def _envelope_warning(reasons: Sequence[str]) -> dict[str, Any] | None:
    """The team is outside what the weights file was trained on (size, degree)."""
    if not reasons:
        return None
    return _warning("envelope", "outside the model's training envelope: " + "; ".join(reasons))


def _interval_warning(iv: Mapping[str, Any]) -> dict[str, Any] | None:
    """The agreed error bar (else the robots' own, median) is wider than INTERVAL_BOUND."""
    width = iv.get("agreed_rel_halfwidth")
    which = "agreed estimate's"
    if width is None:
        width, which = iv.get("local_rel_halfwidth_median"), "robots' own estimates' (median)"
    if width is None or not width > INTERVAL_BOUND:
        return None
    return _warning(
        "interval",
        f"the {which} error bar is wide: +/- {100 * width:.0f} % (the "
        f"bound is {100 * INTERVAL_BOUND:.0f} %): on teams like this the model was "
        "often far off (docs/trust.md)",
    )


def _bound_warning(
    robots: Mapping[str, Mapping[str, Any]], scored: Sequence[Group]
) -> dict[str, Any] | None:
    """Agreed estimates above (1 + BOUND_MARGIN) x their group's proven upper bound: the
    robots that hold them, and by how much at least they are too high."""
    bound = {r: g.upper_bound for g in scored if g.upper_bound is not None for r in g.robots}
    over = {
        rid: (r["agreed"], bound[rid])
        for rid, r in robots.items()
        if rid in bound and r.get("agreed") is not None
        and r["agreed"] > (1.0 + BOUND_MARGIN) * bound[rid]
    }  # fmt: skip
    if not over:
        return None
    est, ub = max(over.values(), key=lambda p: p[0] / p[1])
    return _warning(
        "bound",
        f"the agreed estimate {est:.4g} of robot(s) {_short(sorted(over))} is above {ub:.4g}, "
        f"an upper bound on lambda_2 that the team's hop levels and degrees prove "
        f"(agent/bounds.py): it is at least {100 * (est / ub - 1):.0f} % too high",
        sorted(over),
    )


def _agreement_warning(
    robots: Mapping[str, Mapping[str, Any]], kinds: Sequence[str]
) -> dict[str, Any] | None:
    """The robots' agreed values differ by more than AGREE_SPREAD: the odd ones out."""
    agreed = {rid: r["agreed"] for rid, r in robots.items() if r.get("agreed") is not None}
    if not agreed or not max(agreed.values()) - min(agreed.values()) > AGREE_SPREAD:
        return None
    values, counts = np.unique(list(agreed.values()), return_counts=True)
    common = values[int(np.argmax(counts))]
    odd = sorted(rid for rid, v in agreed.items() if abs(v - common) > AGREE_SPREAD)
    why = (
        f"the faults ({', '.join(kinds)}) held back or cut off part of the agreement"
        if kinds
        else "states arrived late during the agreement"
    )
    return _warning(
        "agreement",
        f"the robots' agreed estimates differ by "
        f"{max(agreed.values()) - min(agreed.values()):.3g}: robot(s) {_short(odd)} "
        f"agreed on other values than the {int(counts.max())} robot(s) at "
        f"{common:.4f} ({why})",
        odd,
    )


def _not_closed_warning(done: Mapping[str, Mapping[str, Any]]) -> dict[str, Any] | None:
    """Flood robots that finished with a topology that is not closed (``done``: the finished
    robots' final records)."""
    open_ = sorted(rid for rid, f in done.items() if f.get("closed") is False)
    if not open_:
        return None
    return _warning(
        "not-closed",
        f"robot(s) {_short(open_)} ended with a topology that is not "
        "closed: their estimate is the lambda_2 of a part of their team, not of "
        "the team (raise --rounds, or see the faults)",
        open_,
    )


def _split_warning(
    done: Mapping[str, Mapping[str, Any]], kinds: Sequence[str]
) -> dict[str, Any] | None:
    """Finished flood robots that hold different teams."""
    # a team is its robots and its confirmed links: robots that stopped before a fault's
    # news reached them hold the same robots with other links
    teams = {
        (tuple(f["component"]), f.get("links"))
        for f in done.values()
        if isinstance(f.get("component"), list)
    }
    if len(teams) <= 1:
        return None
    sizes = sorted((len(t) for t, _ in teams), reverse=True)
    return _warning(
        "split",
        f"the robots ended in {len(teams)} different teams (sizes "
        f"{', '.join(map(str, sizes))}): each estimate is its own team's lambda_2"
        + (f" (faults: {', '.join(kinds)})" if kinds else ""),
    )


def _missed_warning(
    missed: Missed, waited: int, team_size: int, period_ms: float
) -> dict[str, Any]:
    """States no fault explains were missed: what to raise."""
    if period_ms:
        use = max(round_ms_needed(team_size), 2 * period_ms)
        fix = f"the period is shorter than a round takes: use a longer --period-ms ({use:g})"
    else:
        fix = "the round timeout is shorter than a round takes: raise --round-timeout-ms"
    return _warning(
        "missed",
        f"{missed.states} of {waited} states were missed by {missed.robots} "
        f"of {team_size} robots (a live neighbour's state not in by the end of its "
        "round, no fault to explain it): those rounds went on without them and the "
        f"estimates are off; {fix}",
    )


def _late_warning(waited: int, late: int) -> dict[str, Any] | None:
    """More than LATE_SHARE of the states waited for arrived after their round."""
    if not waited or not late / waited > LATE_SHARE:
        return None
    return _warning(
        "late",
        f"{late} of {waited} states ({100 * late / waited:.1f} %) arrived "
        "after their round ended (round timeout, or a period shorter than a round): "
        "those rounds went on without them",
    )
