"""What a run reports: robot logs read back, each robot and the run classified, the report.

The run record these feed (summary.json) is orchestrator/results/summary.py; `format_report` is the
human report of one (docs/orchestrator.md, "The report").
"""

from __future__ import annotations

import json
import math
import statistics
from collections import Counter
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from orchestrator import describe
from orchestrator.results.summary import RobotStatus, RunStatus, RunSummary

#: why a robot's Inbox drops a message (agent/wire.py REASONS), for the report's legend
DROP_REASONS = {
    "stale": "arrived after the robot had moved past its round: too late to be used",
    "injected": "dropped by a --drop or partition fault",
    "dead": "from a neighbour already declared dead",
    "duplicate": "a second copy of a state already heard",
    "ahead": "too many rounds ahead of the robot",
    "overflow": "the robot's receive queue was full",
    "off_link": "from a robot not linked to the receiver in that round (a moving team)",
}


def read_log(path: Path) -> list[dict[str, Any]]:
    """JSON-lines records of one robot; a torn last line (killed mid-write) is skipped."""
    try:
        lines = path.read_text(encoding="utf-8", errors="replace").splitlines()
    except OSError:
        return []
    records = []
    for line in lines:
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict):
            records.append(rec)
    return records


@dataclass
class LogStats:
    """What one robot's log says."""

    started: bool = False
    ready_time: float | None = None
    rounds_completed: int = 0
    missing: int = 0
    heard: int = 0  # states heard in time, over every round
    late: int = 0
    dead: list[str] = field(default_factory=list)
    dropped: dict[str, int] = field(default_factory=dict)
    round_ms: list[float] = field(default_factory=list)
    faults: list[dict[str, Any]] = field(default_factory=list)
    #: (sender, round, indices of the receiver's drop rules that dropped it; None in a log
    #: without them) of each state an injected fault dropped
    injected: list[tuple[str, int, list[int] | None]] = field(default_factory=list)
    #: (sender, round, end of the round (Unix s), its duration (s)) of every state not heard
    unheard: list[tuple[str, int, float, float]] = field(default_factory=list)
    estimates: dict[int, float] = field(default_factory=dict)  # round -> the round's estimate
    partial: set[int] = field(default_factory=set)  # rounds whose estimate is ``partial``
    agreed: dict[int, float] = field(default_factory=dict)  # agreement round -> agreed so far
    #: a robot that acts (agent/acting.py): round -> its position in that round, and its mode
    positions: dict[int, list[float]] = field(default_factory=dict)
    modes: dict[int, str] = field(default_factory=dict)
    final: dict[str, Any] | None = None
    last_time: float | None = None


def _number(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


# long: one branch per record type, read top to bottom
def log_stats(records: Iterable[Mapping[str, Any]]) -> LogStats:
    """Counts from the records of one robot's log (docs/protocol.md, per-robot log)."""
    s = LogStats()
    dropped: Counter[str] = Counter()
    for rec in records:
        kind = rec.get("type")
        if isinstance(rec.get("time"), (int, float)):
            s.last_time = float(rec["time"])
        if kind == "start":
            s.started = True
        elif kind == "ready":
            s.ready_time = rec.get("time")
        elif kind in ("round", "agree"):
            s.rounds_completed = max(s.rounds_completed, int(rec.get("round", -1)) + 1)
            late = set(rec.get("late") or [])
            unheard = set(rec.get("missing") or []) | late
            s.missing += len(unheard)
            s.heard += len(rec.get("heard") or [])
            end, ms = rec.get("time"), rec.get("duration_ms")
            if unheard and isinstance(end, (int, float)) and isinstance(ms, (int, float)):
                rnd = int(rec.get("round", -1))
                s.unheard += [(str(n), rnd, float(end), ms / 1e3) for n in sorted(unheard)]
            s.late += len(late)
            for d in rec.get("dead") or []:
                if d not in s.dead:
                    s.dead.append(d)
            if isinstance(rec.get("duration_ms"), (int, float)):
                s.round_ms.append(float(rec["duration_ms"]))
            for reason, n in (rec.get("dropped") or {}).items():
                dropped[reason] += int(n)  # per-round counts; the final record has the totals
            est = rec.get("estimate")
            if kind == "round" and isinstance(est, (int, float)) and not isinstance(est, bool):
                s.estimates[int(rec.get("round", -1))] = float(est)
                if rec.get("partial") is True:
                    s.partial.add(int(rec.get("round", -1)))
            pos = rec.get("pos")
            if kind == "round" and isinstance(pos, list) and all(_number(x) for x in pos):
                s.positions[int(rec.get("round", -1))] = [float(x) for x in pos]
                if isinstance(rec.get("mode"), str):
                    s.modes[int(rec.get("round", -1))] = rec["mode"]
            agreed = rec.get("agreed")
            if kind == "agree" and isinstance(agreed, int | float) and not isinstance(agreed, bool):
                s.agreed[int(rec.get("round", -1))] = float(agreed)
            for entry in rec.get("injected") or []:  # [sender, round, rules]
                if isinstance(entry, list) and len(entry) in (2, 3) and isinstance(entry[1], int):
                    rules = entry[2] if len(entry) == 3 and isinstance(entry[2], list) else None
                    s.injected.append((str(entry[0]), entry[1], rules))
        elif kind == "revived":  # its token came back: not dead at the end
            if rec.get("robot") in s.dead:
                s.dead.remove(rec["robot"])
        elif kind == "fault":
            s.faults.append(dict(rec))
        elif kind == "final":
            s.final = dict(rec)
            if isinstance(rec.get("rounds_completed"), int):
                s.rounds_completed = rec["rounds_completed"]
    final_dropped = (s.final or {}).get("dropped")
    s.dropped = {k: int(v) for k, v in (final_dropped or dropped).items() if int(v)}
    return s


def by_round(stats: Mapping[str, LogStats], truth: float) -> dict[str, list[Any]]:
    """Error against rounds: for each model round in which some robot logged an estimate,
    the MAE of those estimates against ``truth`` and how many robots it is over."""
    rounds = sorted({t for st in stats.values() for t in st.estimates})
    out: dict[str, list[Any]] = {"round": [], "mae": [], "robots": []}
    for t in rounds:
        vals = [st.estimates[t] for st in stats.values() if t in st.estimates]
        out["round"].append(t)
        out["mae"].append(sum(abs(v - truth) for v in vals) / len(vals))
        out["robots"].append(len(vals))
    return out


def classify(
    *,
    finished: bool,
    doomed: bool,
    ready: bool,
    returncode: int | None,
    stopped_by: str | None,
    interrupted: bool,
    timed_out: bool,
) -> RobotStatus:
    """One word per robot: done, killed, not-ready, interrupted, timeout, stopped, crashed."""
    if finished:
        return "done"
    if doomed and returncode == -9:
        return "killed"
    if interrupted:  # Ctrl-C or SIGTERM: whatever the robot was doing, spawning included
        return "interrupted"
    if not ready:
        return "not-ready"
    if stopped_by is not None:
        return "interrupted" if interrupted else "timeout" if timed_out else "stopped"
    return "crashed"


def run_status(
    statuses: Mapping[str, str],
    doomed: Iterable[str],
    *,
    interrupted: bool,
    started: bool,
    timed_out: bool,
    missed: int = 0,
) -> RunStatus:
    """ok when every robot that no fault killed is done and no robot missed a state that no
    fault explains (``missed``: trust.missed); degraded when they are done but some did."""
    if interrupted:
        return "interrupted"
    if not started:
        return "not-ready"
    if timed_out:
        return "timeout"
    gone = set(doomed)
    ok = all(s == "done" or (rid in gone and s == "killed") for rid, s in statuses.items())
    if not ok:
        return "failed"
    return "degraded" if missed else "ok"


def errors(
    estimates: Mapping[str, float | None], truth: float
) -> tuple[dict[str, float | None], float | None]:
    """Signed error per robot and the mean absolute error over robots with an estimate."""
    err = {rid: (None if e is None else e - truth) for rid, e in estimates.items()}
    vals = [abs(e) for e in err.values() if e is not None]
    return err, (sum(vals) / len(vals) if vals else None)


def median(values: Iterable[float]) -> float | None:
    vals = list(values)
    return statistics.median(vals) if vals else None


def _num(x: float | None, width: int, digits: int = 4, signed: bool = False) -> str:
    if x is None:
        return "-".rjust(width)
    return f"{x:+.{digits}f}".rjust(width) if signed else f"{x:.{digits}f}".rjust(width)


def tracking_lines(summary: RunSummary) -> list[str]:
    """A moving run's lines (orchestrator/results/tracking.py; none for a static run)."""
    from orchestrator.results.tracking import report_lines

    return report_lines(summary)


def format_report(summary: RunSummary, quiet: bool = False) -> str:
    """The human report: the header, the per-robot table (robot, estimate, error, rounds,
    missing, status; left out with ``quiet``, for big teams), then the totals, warnings and
    faults."""
    topo, w = summary.topology, summary.weights
    if w is not None:
        what = describe.model_text("gnn", w.steps, w.file, w.readout)
    else:
        est = summary.estimator
        what = describe.model_text(est.name, est.steps, None, "local")
    lines = [
        f"run {summary.run_id}: {topo.name} ({topo.robots} robots, {topo.links} links), {what}",
    ]
    agree = summary.agreement
    show_agreed = bool(agree.robots)
    scored = summary.scored_against
    by_group = bool(scored.why)
    if not quiet:
        lines += _table(summary, show_agreed=show_agreed, by_group=by_group)
    lines += _score_lines(summary, show_agreed=show_agreed, by_group=by_group)
    lines += _security_lines(summary)
    rows = summary.by_round
    if len(rows.round) > 1 and summary.timeline is None:  # its convergence (moving: tracking)
        pairs = list(zip(rows.round, rows.mae, strict=True))
        shown = [p for p in pairs if p[0] & (p[0] - 1) == 0 or p is pairs[-1]]
        lines.append("MAE by round: " + ", ".join(f"{t}: {m:.2g}" for t, m in shown))
    lines += tracking_lines(summary)
    for warning in summary.warnings:
        lines.append(f"warning: {warning.message}")
    for f in summary.faults:
        fired = ", ".join(_fired(e) for e in f["fired"]) or "did not fire"
        lines.append(f"fault [{f['index']}] {f['description']}: {fired}")
    if summary.surviving.lost:
        lines.append(f"lost: {', '.join(summary.surviving.lost)}")
    if summary.dropped:
        known = [f"{k}: {DROP_REASONS[k]}" for k in summary.dropped if k in DROP_REASONS]
        lines.append(
            "dropped messages: "
            + ", ".join(f"{k} {v}" for k, v in summary.dropped.items())
            + (f" ({'; '.join(known)})" if known else "")
        )
    whys = [(rid, r.why) for rid, r in summary.robots.items() if r.why is not None]
    lines += [f"robot {rid}: {why}" for rid, why in whys[:10]]  # orchestrator/reach.py
    if len(whys) > 10:
        lines.append(f"... and {len(whys) - 10} more robots not ready (summary.json: why)")
    t = summary.timings
    parts = [f"ready {_s(t.ready_s)}", f"rounds {_s(t.rounds_s)}"]
    if t.round_median_ms is not None:
        parts.append(f"median round {t.round_median_ms:.2f} ms")
    parts.append(f"total {_s(t.total_s)}")
    lines.append("timings: " + ", ".join(parts))
    lines.append(f"status: {summary.status}; run directory {summary.run_dir}")
    return "\n".join(lines)


def _score_lines(summary: RunSummary, *, show_agreed: bool, by_group: bool) -> list[str]:
    """The truth and the errors, the agreed estimate, the error bars, the traffic."""
    scored, agree = summary.scored_against, summary.agreement
    line = f"true lambda_2 {summary.true_lambda2:.4f}"
    bound = scored.groups[0].upper_bound if len(scored.groups) == 1 else None
    if bound is not None and summary.estimator.name != "flood":
        line += f" (proven upper bound from hop levels and degrees {bound:.4f})"
    if by_group:
        groups = scored.groups
        line += (
            f"; scored against each robot's group ({scored.why}): {len(groups)} group(s), "
            + ", ".join(f"{len(g.robots)} robots {g.lambda2:.4f}" for g in groups[:4])
            + (" ..." if len(groups) > 4 else "")
        )
    if summary.mae is not None and summary.paper_l1 is not None:
        line += (
            f"; MAE {summary.mae:.4f} (paper's L1 {summary.paper_l1:.4f}) over "
            f"{summary.estimated} robots"
        )
    rel = summary.rel_error
    if rel.median is not None and rel.max is not None:
        line += f"; relative error median {100 * rel.median:.1f} %, worst {100 * rel.max:.1f} %"
    if summary.team_estimate is not None:
        line += f"; team estimate (global readout) {summary.team_estimate:.4f}"
    lines = [line]
    if show_agreed and agree.estimate is not None:
        arel = summary.agreed_rel_error.median
        iv = agree.interval
        lines.append(
            f"agreed team estimate {agree.estimate:.4f} on {agree.robots} robots "
            f"(spread {agree.spread or 0.0:.2e})"
            + ("" if agree.mae is None else f", MAE {agree.mae:.4f}")
            + ("" if arel is None else f", relative error median {100 * arel:.1f} %")
            + ("" if iv is None else f"; 90 % interval [{iv[0]:.4f}, {iv[1]:.4f}]")
            + (
                " (cut at the proven bound)"
                if iv is not None and summary.interval.cut_at_bound
                else ""
            )  # fmt: skip
        )
    ivs = summary.interval
    if ivs.local_rel_halfwidth_median is not None:
        cover = ivs.local_coverage
        lines.append(
            f"robots' own error bars: median +/- {100 * ivs.local_rel_halfwidth_median:.0f} %"
            + ("" if cover is None else f", holding the truth for {100 * cover:.0f} % of robots")
        )
    traffic = summary.traffic
    if traffic.msg_bytes_median is not None:
        team = traffic.team
        lines.append(
            f"traffic: {team.sent_msgs} messages, {team.sent_bytes} bytes sent "
            f"(per robot median {traffic.sent_bytes_per_robot_median or 0:.0f} bytes; a "
            f"message median {traffic.msg_bytes_median:.0f}, largest {traffic.msg_bytes_max} "
            "bytes)"
        )
    return lines


def _table(summary: RunSummary, *, show_agreed: bool, by_group: bool) -> list[str]:
    """The per-robot table: its header and one row per robot."""
    robots = summary.robots
    width = max([5] + [len(r) for r in robots])
    lines = [
        f"{'robot'.ljust(width)}  {'estimate':>9}  {'error':>9}  {'rel_err':>7}  "
        + (f"{'truth':>7}  " if by_group else "")
        + (f"{'agreed':>9}  " if show_agreed else "")
        + f"{'rounds':>6}  {'missing':>7}  status"
    ]
    for rid, r in robots.items():
        rel = r.rel_error
        lines.append(
            f"{rid.ljust(width)}  {_num(r.estimate, 9)}  {_num(r.error, 9, signed=True)}"
            + f"  {'-' if rel is None else f'{100 * rel:.1f}%':>7}"
            + (f"  {_num(r.truth, 7)}" if by_group else "")
            + (f"  {_num(r.agreed, 9)}" if show_agreed else "")
            + f"  {r.rounds_completed:>6}  {r.missing:>7}  {r.status}"
        )
    return lines


def _security_lines(summary: RunSummary) -> list[str]:
    """The security line and the --netns network lines."""
    lines = []
    sec = summary.security
    lines.append(
        describe.security_text(
            sec.tls,
            keys_kept=sec.keys_kept,
            made_s=sec.credentials_s,
            keys_removed=sec.keys_removed,
        )
    )
    net = summary.network
    if net:
        kinds = [link["kind"] for link in net["links"]]
        lines.append(
            describe.network_text(
                len(net["robots"]),
                len(kinds),
                kinds.count("tap+relay"),
                setup_s=net.get("setup_s"),
                left=list(net.get("left") or []),
            )
        )
        for err in net.get("errors") or []:
            lines.append(f"network error: {err}")
    return lines


def _s(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f} s"


def _fired(e: Mapping[str, Any]) -> str:
    # a drop fault's receiving robots are not listed here; a network fault has no robot
    many = "," in str(e.get("robot", "")) or "robot" not in e
    where = [e["event"]] if many else [f"robot {e['robot']}", e["event"]]
    if e.get("round") is not None:
        where.append(f"round {e['round']}")
    if e.get("time_s") is not None:
        where.append(f"t = {e['time_s']:.3f} s")
    return " ".join(where)
