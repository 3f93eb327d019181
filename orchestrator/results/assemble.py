"""Assemble the run record (summary.json) from a run's plan and what happened in it.

`build_summary(plan, record)`: the plan (orchestrator/plan.py) says what was meant, the
`RunRecord` (returned by runner.TeamRun) what happened: processes, results, signals, times.
The robots' logs (in the run directory) give each robot's rounds and each fault's effect.
Nothing here reads a command line back or imports the runner.
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent import wire
from agent.model import NumpyGNN
from agent.world import Timeline
from orchestrator import acting
from orchestrator.faults import count, fault_to_dict
from orchestrator.plan import Plan
from orchestrator.results import report, tracking, trust
from orchestrator.results import summary as sm
from orchestrator.rundir import RunDir
from orchestrator.topology import Topology


@dataclass(frozen=True)
class ProcessRecord:
    """One spawned agent process as it ended."""

    pid: int
    returncode: int | None
    exit_signal: str | None


@dataclass(frozen=True)
class RunRecord:
    """What happened in one run (times are time.monotonic() unless named epoch)."""

    run_dir: RunDir
    router: str
    commands: dict[str, list[str]]
    processes: dict[str, ProcessRecord]
    stopped: dict[str, str]  # robot -> the signal that ended it at the stop
    results: dict[str, wire.Result]
    ready_seen: set[str]
    rss_max: dict[str, int]
    fired: list[dict[str, Any]]  # the orchestrator's own signals (inject.Injector)
    leftover: list[int]
    interrupted: bool
    timed_out: bool
    t_created: float
    t_spawned: float | None
    t_ready: float | None
    t_start: float | None
    t_end: float | None
    t0_epoch: float
    start_epoch: float | None
    credentials_s: float | None = None  # time to make the run's credentials (None: insecure)
    keys_removed: int = 0  # private keys deleted when the run ended
    network: dict[str, Any] | None = None  # --netns: layout, cost, relay counters
    why: Mapping[str, str] = dataclasses.field(default_factory=dict)  # orchestrator/reach.py
    #: --hosts: host -> its worker's lost links and exit in one line, and the robots that
    #: counts killed (orchestrator/outages.py)
    hosts: Mapping[str, tuple[str, tuple[str, ...]]] = dataclasses.field(default_factory=dict)


def _rel(t: Any, origin: float | None) -> float | None:
    if not isinstance(t, (int, float)) or origin is None:
        return None
    return round(float(t) - origin, 6)


#: every robot's log stats, by robot id
Stats = dict[str, report.LogStats]


def read_stats(plan: Plan, run: RunRecord) -> Stats:
    """What every robot's log says (orchestrator/results/report.py `log_stats`), read once:
    `build_summary` and a moving run's pictures take the same."""
    return {
        rid: report.log_stats(report.read_log(run.run_dir.robot_log(rid)))
        for rid in plan.topology.ids
    }


def _robots(plan: Plan, run: RunRecord, stats: Stats) -> tuple[dict[str, Any], dict[str, Any]]:
    """Per-robot entries (without estimates) and the per-robot log stats."""
    doomed = plan.schedule.doomed()
    stopped = run.stopped
    robots: dict[str, Any] = {}
    for rid in plan.topology.ids:
        st = stats[rid]
        child = run.processes.get(rid)
        res = run.results.get(rid)
        final = st.final or {}
        finished = (res is not None and res.status == "done") or final.get("status") == "done"
        rc = child.returncode if child is not None else None
        status = report.classify(
            finished=finished,
            doomed=rid in doomed,
            ready=rid in run.ready_seen or st.ready_time is not None,
            returncode=rc,
            stopped_by=stopped.get(rid),
            interrupted=run.interrupted,
            timed_out=run.timed_out,
        )
        rss = run.rss_max.get(rid)
        robots[rid] = {
            "status": status,
            "estimate": None,
            "error": None,
            "rounds_completed": res.rounds if res is not None else st.rounds_completed,
            "missing": st.missing,
            "late": st.late,
            "dead_neighbors": st.dead,
            "dropped": st.dropped,
            "final_status": final.get("status", res.status if res is not None else None),
            "pid": child.pid if child is not None else None,
            "exit_code": rc,
            "exit_signal": child.exit_signal if child is not None else None,
            "stopped_by": stopped.get(rid),
            "ready_s": _rel(st.ready_time, run.t0_epoch),
            "round_ms_median": report.median(st.round_ms),
            "rss_mb": None if rss is None else round(rss / 2**20, 1),
            "remote": rid in plan.remote,
            "why": run.why.get(rid),
            "log": str(run.run_dir.robot_log(rid)),
            "output": str(run.run_dir.robot_output(rid)),
            "command": run.commands.get(rid, []),
        }
    return robots, stats


def _estimates(
    plan: Plan, run: RunRecord, robots: dict[str, Any], stats: dict[str, Any]
) -> float | None:
    """Fill each robot's estimate; for a global model apply the readout; the team estimate."""
    done = [rid for rid, r in robots.items() if r["status"] == "done"]
    if plan.readout == "global" and plan.weights is not None:
        states = []
        for rid in done:  # the result message, or the final record's copy of h(T)
            res, final = run.results.get(rid), stats[rid].final or {}
            if res is not None:
                states.append(res.h)
            elif isinstance(final.get("state"), list):
                states.append(np.asarray(final["state"], dtype=np.float64))
        if not states:
            return None
        team = NumpyGNN(plan.weights).readout_global(states)
        for rid in done:
            robots[rid]["estimate"] = team
        return team
    for rid, r in robots.items():
        res = run.results.get(rid)
        est = res.estimate if res is not None else (stats[rid].final or {}).get("estimate")
        r["estimate"] = float(est) if isinstance(est, (int, float)) else None
    return None


def _agreed(
    plan: Plan, run: RunRecord, robots: dict[str, Any], stats: dict[str, Any], truth: float
) -> dict[str, Any]:
    """Each robot's agreed team estimate (result message, else final record) and the team's
    agreement: the spread between robots and the MAE of the agreed estimates."""
    for rid, r in robots.items():
        res, final = run.results.get(rid), stats[rid].final or {}
        agreed = res.agreed if res is not None else final.get("agreed")
        over = res.agreed_over if res is not None else final.get("agreed_over", 0)
        r["agreed"] = float(agreed) if isinstance(agreed, (int, float)) else None
        r["agreed_over"] = over if isinstance(over, int) else 0
    vals = [r["agreed"] for r in robots.values() if r["agreed"] is not None]
    return {
        "rounds": plan.options.agree_rounds,
        "robots": len(vals),
        "estimate": float(np.mean(vals)) if vals else None,
        "spread": float(max(vals) - min(vals)) if vals else None,
    }  # with the MAE and the interval: summary.Agreement


def _traffic(robots: dict[str, Any], stats: dict[str, Any]) -> sm.Traffic:
    """Each robot's traffic (its final record's) and the team's: messages and payload bytes
    on the state keys, sent and received; bytes per message sent, median and largest."""
    per: dict[str, Any] = {}
    for rid in robots:
        t = (stats[rid].final or {}).get("traffic")
        per[rid] = t if isinstance(t, dict) else None
        robots[rid]["traffic"] = per[rid]
    have = [t for t in per.values() if t]
    sent = [t["sent_bytes"] for t in have]
    medians = [t["msg_bytes_median"] for t in have if t.get("msg_bytes_median") is not None]
    maxes = [t["msg_bytes_max"] for t in have if t.get("msg_bytes_max") is not None]
    return sm.Traffic(
        team=sm.TeamTraffic(
            **{
                k: sum(int(t.get(k) or 0) for t in have)
                for k in ("sent_msgs", "sent_bytes", "recv_msgs", "recv_bytes")
            }
        ),
        sent_bytes_per_robot_median=report.median(sent),
        msg_bytes_median=report.median(medians),
        msg_bytes_max=max(maxes) if maxes else None,
    )


#: a kill that reached a robot whose rounds were done (its result is in, or its final record
#: says done: it landed as the robot was finishing) changed nothing: reported as not fired.
#: (A stall's SIGSTOP is not: a stalled robot resumes and finishes, done either way.)
_ROUND_SIGNALS = ("SIGKILL",)


class Credit:
    """What a fault kind's ``credit`` (orchestrator/faults.py) reads the run's record with,
    for fault ``k``: the events it fired so far (``fired``), the plan, the run, the logs."""

    def __init__(
        self,
        plan: Plan,
        run: RunRecord,
        stats: dict[str, Any],
        k: int,
        fired: list[dict[str, Any]],
    ) -> None:
        self.plan, self.run, self.stats, self.k, self.fired = plan, run, stats, k, fired

    def drops(self) -> dict[str, Any]:
        """The states its own drop rules dropped (the receivers' logs: each injected drop
        names the rules that dropped it; one drop may count for several overlapping faults)."""
        n, receivers = self.plan.schedule.credited_drops(
            self.k, {rid: st.injected for rid, st in self.stats.items()}
        )
        event = f"{count(n, 'state')} dropped at {count(len(receivers), 'receiving robot')}"
        return {"fault": self.k, "robot": ",".join(receivers), "event": event, "dropped": n}

    def agent_started(self, robot: str, from_round: int) -> list[dict[str, Any]]:
        """The agent hook robot ``robot`` was started with (none if it was not started)."""
        if robot not in self.run.commands:
            return []
        hooks = self.plan.schedule.hooks[robot]
        event = "agent started with"
        if hooks.delay_ms is not None:
            event += f" --delay-ms {hooks.delay_ms.to_text()}"
        if hooks.delay_jitter_ms:
            event += f" --delay-jitter-ms {hooks.delay_jitter_ms:g}"
        return [{"fault": self.k, "robot": robot, "event": event, "round": from_round}]

    def network(self) -> dict[str, Any]:
        """What a network fault did (see `_net_credit`)."""
        return _net_credit(self.plan, self.run, self.stats, self.k, self.fired)


def _settled(e: dict[str, Any], robots: dict[str, Any]) -> dict[str, Any]:
    """A kill that reached a robot already done is reported as not fired."""
    rid = str(e.get("robot"))
    if e.get("event") in _ROUND_SIGNALS and robots.get(rid, {}).get("status") == "done":
        return {
            **e,
            "event": f"not fired: the robot had finished its rounds when the {e['event']} "
            "reached it",
            "signal": e["event"],
            "not_fired": True,
        }
    return e


def _faults(
    plan: Plan, run: RunRecord, stats: dict[str, Any], robots: dict[str, Any]
) -> list[dict[str, Any]]:
    """Per fault: what it is, its plan line, what it fired (the orchestrator's signals with
    their lag, the agent hooks' log records, and what its kind credits it with)."""
    out = []
    for k, fault in enumerate(plan.faults):
        fired = [_settled(dict(e), robots) for e in run.fired if e["fault"] == k]
        robot = getattr(fault, "robot", None)
        for rec in stats[robot].faults if robot in stats else []:
            if rec.get("fault") in fault.hook_events:
                fired.append(
                    {
                        "fault": k,
                        "robot": robot,
                        "event": f"{rec.get('fault')} (agent hook)",
                        "by": "agent",
                        "round": rec.get("round"),
                        "time_s": _rel(rec.get("time"), run.start_epoch),
                    }
                )
        fired.extend(fault.credit(Credit(plan, run, stats, k, fired)))
        fired.sort(key=lambda e: (e.get("time_s") is None, e.get("time_s") or 0.0))
        lags = [e["lag_s"] for e in fired if isinstance(e.get("lag_s"), (int, float))]
        out.append(
            {
                "index": k,
                "kind": fault.kind,
                "fault": fault_to_dict(fault),
                "description": fault.describe(),
                "plan": plan.lines[k],
                "fired": fired,
                "lag_s": max(lags) if lags else None,
            }
        )
    return out


def _net_credit(
    plan: Plan, run: RunRecord, stats: dict[str, Any], k: int, fired: list[dict[str, Any]]
) -> dict[str, Any]:
    """What network fault k did: the states its links' robots did not hear while it was on
    (a round that overlaps its span); for a loss on relayed links, the frames the relay
    lost on them, and for a delay the frames it held (frames the relay or the network lost
    otherwise are theirs, not a delay's)."""
    ons = [e["time_s"] for e in fired if e.get("by") == "network" and e.get("on")]
    offs = [e["time_s"] for e in fired if e.get("by") == "network" and e["event"] == "undone"]
    actions = [a for a in plan.schedule.net if a.fault == k]
    links = {frozenset(x) for a in actions for x in a.links}
    unheard = 0
    if ons and run.start_epoch is not None:
        on, off = ons[0], offs[0] if offs else float("inf")
        for rid, st in stats.items():
            for sender, _, end, dur in st.unheard:
                t_end = end - run.start_epoch
                if frozenset((rid, sender)) in links and t_end >= on and t_end - dur <= off:
                    unheard += 1
    on_links = count(len(links), "link")
    event = f"{count(unheard, 'state')} not heard on its {on_links} while it was on"
    out: dict[str, Any] = {"fault": k, "event": event, "by": "network", "unheard": unheard}
    relay = (run.network or {}).get("relay") or {}
    loses = any(a.what == "impair" and a.loss > 0 for a in actions)
    holds = any(a.what == "impair" and (a.delay_ms > 0 or a.jitter_ms > 0) for a in actions)
    if relay and (loses or holds) and plan.layout is not None:
        ids = {str(plan.layout.link_index(*x)) for x in links}
        frames = lost = delayed = 0
        for j in ids & set(relay):
            for d in relay[j].values():
                frames, lost = frames + d["frames"], lost + d["lost"]
                delayed += d.get("delayed", 0)
        if frames:
            out["relay_frames"] = frames
            out["event"] += f"; the relay carried {count(frames, 'frame')} on them"
            if loses:
                out["relay_lost"] = lost
                out["event"] += f", lost {lost}"
            if holds:
                out["relay_delayed"] = delayed
                out["event"] += f", held {delayed}"
    return out


def _security(plan: Plan, run: RunRecord) -> sm.Security:
    creds = plan.credentials
    return sm.Security(
        tls=plan.secure,
        acl=plan.secure,
        credentials=None if creds is None else str(creds.root),
        credentials_s=run.credentials_s,
        keys_kept=bool(plan.secure and plan.options.keep_credentials),
        keys_removed=run.keys_removed,
    )


def _interval(iv: Any) -> tuple[float, float] | None:
    return None if iv is None else (float(iv[0]), float(iv[1]))


def _robot_traffic(t: Mapping[str, Any] | None) -> sm.RobotTraffic | None:
    """The final record's traffic counters (docs/protocol.md), the ones the summary keeps."""
    if not t:
        return None
    return sm.RobotTraffic(
        sent_msgs=int(t.get("sent_msgs") or 0),
        sent_bytes=int(t.get("sent_bytes") or 0),
        recv_msgs=int(t.get("recv_msgs") or 0),
        recv_bytes=int(t.get("recv_bytes") or 0),
        msg_bytes_median=t.get("msg_bytes_median"),
        msg_bytes_max=t.get("msg_bytes_max"),
    )


def _robot_record(r: Mapping[str, Any]) -> sm.RobotSummary:
    """One robot's typed record from the entry the steps above filled in."""
    return sm.RobotSummary(
        status=r["status"],
        estimate=r["estimate"],
        truth=r["truth"],
        error=r["error"],
        rel_error=r["rel_error"],
        rounds_completed=r["rounds_completed"],
        agreed=r["agreed"],
        agreed_over=r["agreed_over"],
        agreed_error=r["agreed_error"],
        agreed_rel_error=r["agreed_rel_error"],
        interval=_interval(r["interval"]),
        agreed_interval=_interval(r["agreed_interval"]),
        covered=r["covered"],
        agreed_covered=r["agreed_covered"],
        traffic=_robot_traffic(r["traffic"]),
        closed=r.get("closed"),
        exact_round=r.get("exact_round"),
        missing=r["missing"],
        late=r["late"],
        dead_neighbors=tuple(r["dead_neighbors"]),
        dropped=dict(r["dropped"]),
        final_status=r["final_status"],
        pid=r["pid"],
        exit_code=r["exit_code"],
        exit_signal=r["exit_signal"],
        stopped_by=r["stopped_by"],
        ready_s=r["ready_s"],
        round_ms_median=r["round_ms_median"],
        rss_mb=r["rss_mb"],
        remote=r["remote"],
        why=r["why"],
        log=r["log"],
        output=r["output"],
        command=tuple(r["command"]),
    )


def _spread(values: list[float | None]) -> sm.Spread:
    return sm.Spread(**trust.spread_stats(values))


def _weights(plan: Plan) -> sm.WeightsInfo | None:
    if plan.weights is None:
        return None
    return sm.WeightsInfo(
        file=str(plan.options.weights),
        readout=plan.readout,
        steps=plan.weights.config.steps,  # the file's T (a moving run's windows)
        auto=plan.weights_choice,  # why --weights auto chose this file (or null)
    )


def _options(plan: Plan, run: RunRecord) -> sm.OptionsInfo:
    """Every run option as the run took it; ``router``: the endpoint it used."""
    values = {f.name: getattr(plan.options, f.name) for f in dataclasses.fields(plan.options)}
    values = {k: str(v) if isinstance(v, Path) else v for k, v in values.items()}
    return sm.OptionsInfo(**{**values, "router": run.router})


def _timings(run: RunRecord, robots: dict[str, Any], stats: dict[str, Any]) -> sm.Timings:
    t = run
    end = t.t_end or time.monotonic()
    rss = [r["rss_mb"] for r in robots.values() if r["rss_mb"] is not None]
    return sm.Timings(
        spawn_s=None if t.t_spawned is None else t.t_spawned - t.t_created,
        ready_s=None if t.t_ready is None or t.t_spawned is None else t.t_ready - t.t_spawned,
        rounds_s=None if t.t_start is None else end - t.t_start,
        round_median_ms=report.median(ms for st in stats.values() for ms in st.round_ms),
        total_s=time.monotonic() - t.t_created,
        rss_mb_mean=sum(rss) / len(rss) if rss else None,
        rss_mb_max=max(rss) if rss else None,
    )


def _warnings(
    plan: Plan,
    robots: dict[str, Any],
    stats: dict[str, Any],
    finals: dict[str, Any],
    intervals: dict[str, Any],
    missed: trust.Missed,
    scored: list[trust.Group],
) -> tuple[sm.RunWarning, ...]:
    """The run's warnings (orchestrator/results/trust.py)."""
    env = plan.envelope
    found = trust.warnings(
        envelope_reasons=env["reasons"] if env["outside"] else [],
        intervals=intervals,
        robots=robots,
        finals=finals,
        waited=sum(st.heard + st.missing for st in stats.values()),
        late=sum(st.late for st in stats.values()),
        faults=plan.faults,
        estimator=plan.estimator,
        steps=plan.steps,
        team_size=len(plan.topology),
        missed=missed,
        period=trust.period_check(plan.topology, plan.options.clock_ms, plan.estimator),
        period_ms=plan.options.clock_ms,
        scored=scored,
    )
    return tuple(sm.RunWarning(w["kind"], w["message"], tuple(w["robots"])) for w in found)


def _host_warnings(run: RunRecord) -> tuple[sm.RunWarning, ...]:
    """--hosts: one warning per host whose worker lost its router link or ended."""
    return tuple(sm.RunWarning("host", line, robots) for line, robots in run.hosts.values())


def _scored(plan: Plan, stats: Stats) -> tuple[Plan, Stats]:
    """The plan whose topology the robots are scored against: a team that acts' is where it
    ended, weighted (orchestrator/acting.py `final_topology`); any other's is as planned."""
    if plan.mission is None:
        return plan, stats
    return dataclasses.replace(plan, topology=acting.final_topology(plan, stats)), stats


def build_summary(
    plan: Plan, run: RunRecord, stats: Stats | None = None, tl: Timeline | None = None
) -> sm.RunSummary:
    """The run record (summary.py; ``picture`` null: the runner draws it) from the logs
    (``stats``: `read_stats`; ``tl``: the run's `world`; each made here when not given)."""
    plan, stats = _scored(plan, read_stats(plan, run) if stats is None else stats)
    topo, (robots, stats) = plan.topology, _robots(plan, run, stats)
    team_estimate = _estimates(plan, run, robots, stats)
    agreement = _agreed(plan, run, robots, stats, truth := topo.lambda2())
    lost = [rid for rid, r in robots.items() if r["status"] != "done"]
    surviving = _surviving(topo, lost, robots)
    scored, why = trust.groups(topo, lost, plan.faults)
    trust.score(robots, scored)
    mae = _mean_abs(robots, "error")
    finals = {rid: st.final or {} for rid, st in stats.items()}
    bound = scored[0].upper_bound if len(scored) == 1 else None
    intervals = trust.intervals(robots, finals, None if plan.estimator == "flood" else bound)
    missed = trust.missed(stats, plan.faults)
    warned = _warnings(plan, robots, stats, finals, intervals, missed, scored)
    warnings = _host_warnings(run) + warned
    status = _status(plan, run, robots, missed)
    if plan.estimator == "flood":
        _closure(robots, finals)
    traffic = _traffic(robots, stats)
    return sm.RunSummary(
        format=sm.SUMMARY_FORMAT,
        version=sm.SUMMARY_VERSION,
        run_id=plan.run_id,
        status=status,
        exit_status=sm.EXIT_STATUS[status],
        run_dir=run.run_dir.root,
        topology=sm.TopologyInfo(topo.name, topo.source, len(topo), len(topo.links)),
        estimator=sm.EstimatorInfo(name=plan.estimator, readout=plan.readout, steps=plan.steps),
        weights=_weights(plan),
        options=_options(plan, run),
        true_lambda2=truth,
        scored_against=_scoring(scored, why),
        rel_error=_spread([r["rel_error"] for r in robots.values()]),
        agreed_rel_error=_spread([r["agreed_rel_error"] for r in robots.values()]),
        warnings=warnings,
        interval=_intervals(intervals),
        traffic=traffic,
        surviving=surviving,
        mae=mae,
        paper_l1=None if mae is None else mae / 2,
        estimated=sum(1 for r in robots.values() if r["estimate"] is not None),
        team_estimate=team_estimate,
        agreement=_agreement(agreement, robots, intervals),
        by_round=_by_round(stats, truth),
        security=_security(plan, run),
        network=run.network,
        envelope=_envelope(plan.envelope),
        faults=tuple(_faults(plan, run, stats, robots)),
        dropped=_dropped(stats),
        timings=_timings(run, robots, stats),
        leftover_pids=tuple(run.leftover),
        picture=None,
        robots={rid: _robot_record(r) for rid, r in robots.items()},
        **_moving(plan, robots, stats, intervals["agreed"], tl or world(plan, stats)),
    )


def world(plan: Plan, stats: Mapping[str, Any]) -> Timeline | None:
    """The run's graph of every round: the planned one of a moving team, the one its robots'
    logged positions make for a team that acts (orchestrator/acting.py), None otherwise."""
    if plan.mission is None:
        return plan.timeline
    rows = {rid: [st.positions.get(r) for r in range(st.rounds_completed)]
            for rid, st in stats.items()}  # fmt: skip
    rounds = plan.steps
    if not any(p is not None for seq in rows.values() for p in seq):
        return None
    pos = acting.positions(plan.topology.ids, rows, rounds)
    return acting.world(plan.mission, pos, plan.options.period_ms / 1e3)


def _moving(
    plan: Plan, robots: dict[str, Any], stats: dict[str, Any], interval: Any,
    tl: Timeline | None,
) -> dict[str, Any]:  # fmt: skip
    """A moving run's ``motion``, ``timeline`` and ``tracking`` (orchestrator/results/
    tracking.py), and a team that acts' ``mission``; nothing for a static run. A robot not
    done left the graph from the first round it did not complete."""
    if tl is None:
        return {}
    gone = {rid: stats[rid].rounds_completed for rid, r in robots.items() if r["status"] != "done"}
    rows = tracking.timeline(tl, stats, gone, _interval(interval))
    out: dict[str, Any] = {"timeline": rows, "tracking": tracking.tracking(tl, rows)}
    if plan.motion is not None:
        out["motion"] = sm.MotionInfo(**sm.to_json(plan.motion))
    if plan.mission is not None:
        out["mission"] = acting.mission_info(plan, tl, stats, gone)
    return out


def _surviving(topo: Topology, lost: list[str], robots: dict[str, Any]) -> sm.Surviving:
    """The team without its ``lost`` robots, and the MAE of its robots against its lambda_2."""
    surv = topo.without(lost)
    surv_truth = surv.lambda2()
    _, surv_mae = report.errors({r: robots[r]["estimate"] for r in surv.ids}, surv_truth)
    return sm.Surviving(
        robots=tuple(surv.ids),
        lost=tuple(lost),
        links=len(surv.links),
        connected=surv.is_connected() and len(surv) >= 2,
        lambda2=surv_truth,
        mae=surv_mae,
    )


def _mean_abs(robots: dict[str, Any], key: str) -> float | None:
    """The mean of the robots' absolute ``key`` (an error), None when no robot has one."""
    errs = [abs(r[key]) for r in robots.values() if r[key] is not None]
    return float(np.mean(errs)) if errs else None


def _status(
    plan: Plan, run: RunRecord, robots: dict[str, Any], missed: trust.Missed
) -> sm.RunStatus:
    """The run's status (report.run_status) from its robots' and what it missed."""
    return report.run_status(
        {rid: r["status"] for rid, r in robots.items()},
        plan.schedule.doomed(),
        interrupted=run.interrupted,
        started=run.t_start is not None,
        timed_out=run.timed_out,
        missed=missed.states,
    )


def _closure(robots: dict[str, Any], finals: dict[str, Any]) -> None:
    """Fill each flood robot's ``closed`` and ``exact_round`` from its final record."""
    for rid, f in finals.items():
        if f:
            robots[rid]["closed"] = f.get("closed")
            robots[rid]["exact_round"] = f.get("exact_round")


def _scoring(scored: list[trust.Group], why: str | None) -> sm.Scoring:
    return sm.Scoring(
        groups=tuple(sm.GroupInfo(tuple(g.robots), g.lambda2, g.upper_bound) for g in scored),
        why=why,
    )


def _intervals(intervals: dict[str, Any]) -> sm.Intervals:
    return sm.Intervals(
        agreed=_interval(intervals["agreed"]),
        cut_at_bound=intervals["cut_at_bound"],
        agreed_rel_halfwidth=intervals["agreed_rel_halfwidth"],
        local_rel_halfwidth_median=intervals["local_rel_halfwidth_median"],
        local_coverage=intervals["local_coverage"],
    )


def _agreement(
    agreement: dict[str, Any], robots: dict[str, Any], intervals: dict[str, Any]
) -> sm.Agreement:
    return sm.Agreement(
        **agreement,
        mae=_mean_abs(robots, "agreed_error"),
        interval=_interval(intervals["agreed"]),
    )


def _by_round(stats: dict[str, Any], truth: float) -> sm.ByRound:
    rows = report.by_round(stats, truth)
    return sm.ByRound(tuple(rows["round"]), tuple(rows["mae"]), tuple(rows["robots"]))


def _envelope(env: dict[str, Any]) -> sm.Envelope:
    return sm.Envelope(
        outside=env["outside"], reasons=tuple(env["reasons"]), trained_on=env["trained_on"]
    )


def _dropped(stats: dict[str, Any]) -> dict[str, int]:
    """The states the robots dropped, by reason, summed over the team."""
    dropped: dict[str, int] = {}
    for st in stats.values():
        for reason, n in st.dropped.items():
            dropped[reason] = dropped.get(reason, 0) + n
    return dropped
