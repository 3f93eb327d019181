"""The one place faults act: agent hooks at spawn, and signals sent during the run.

`FaultSchedule` turns (faults, topology, T) into data: per robot the `Hooks` its
`AgentConfig` gets (agent/faults.py rules, no flag strings), the signals the orchestrator
sends, and per fault the rules it owns (so its effect is credited to it). Round ranges are
half-open everywhere, ``from_round`` .. ``until_round`` - 1 (agent/faults.py); a fault
without ``until`` lasts to the last model round, T - 1 (the agreement rounds after it are
not affected).

kill  at round r   hook exit_at_round r (the agent SIGKILLs itself at the start of round r)
kill  at time t    SIGKILL from the orchestrator t s after the start signal
stall at round r   hook stop_at_round r (it SIGSTOPs itself); SIGCONT d ms after the
                   orchestrator sees it stopped
stall at time t    SIGSTOP t s after the start, SIGCONT d ms later
delay              hook delay_ms DelayRule(D, from, until) [delay_jitter_ms J] (outgoing)
drop               hook drop DropRule(sender, P, from, until) on the receiving end; a link
                   gets it on both ends
partition          DropRule(sender, 1, from, until) on both ends of every link across the cut
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from agent.config import AgentConfig
from agent.faults import DelayRule, DropRule
from orchestrator.faults import EVERY, Delay, Drop, Fault, FaultError, Kill, Partition, Stall
from orchestrator.procstate import is_frozen
from orchestrator.supervisor import Child
from orchestrator.topology import Topology


@dataclass(frozen=True)
class SignalAction:
    """A signal the orchestrator sends itself (time-triggered kill or stall, stall resume)."""

    fault: int
    robot: str
    signal: str  # "SIGKILL" or "SIGSTOP"
    time: float | None = None  # seconds after the start signal; None: agent hook stops it
    resume_ms: float | None = None  # stall: SIGCONT this long after it is seen stopped


@dataclass(frozen=True)
class Hooks:
    """The fault hooks one robot is started with (fields of the same name in AgentConfig)."""

    exit_at_round: int | None = None
    stop_at_round: int | None = None
    delay_ms: DelayRule | None = None
    delay_jitter_ms: float = 0.0
    drop: tuple[DropRule, ...] = ()

    def apply(self, cfg: AgentConfig) -> AgentConfig:
        return replace(
            cfg,
            exit_at_round=self.exit_at_round,
            stop_at_round=self.stop_at_round,
            delay_ms=self.delay_ms,
            delay_jitter_ms=self.delay_jitter_ms,
            drop=self.drop,
        )


@dataclass
class FaultSchedule:
    """Faults checked against a topology and T, turned into hooks and signal actions."""

    faults: tuple[Fault, ...]
    topology: Topology
    steps: int
    hooks: dict[str, Hooks] = field(default_factory=dict)
    actions: list[SignalAction] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)
    #: per drop or partition fault (by index): its (receiver, rule) pairs, so its effect can
    #: be credited to it from the receivers' logs
    drop_rules: dict[int, list[tuple[str, DropRule]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.hooks = {rid: Hooks() for rid in self.topology.ids}
        for k, fault in enumerate(self.faults):
            self._check(fault)
            self.lines.append(f"[{k}] {fault.describe()}: {self._apply(k, fault)}")
        remote = sorted(self.signalled() & self.topology.remote())
        if remote:
            raise FaultError(
                f"robot(s) {remote} run on other hosts: the orchestrator cannot signal them"
            )

    def signalled(self) -> set[str]:
        """Robots the orchestrator may signal during the run (they must be local)."""
        return {a.robot for a in self.actions}

    def doomed(self) -> set[str]:
        """Robots a kill fault takes out of the team."""
        return {f.robot for f in self.faults if isinstance(f, Kill)}

    def stall_ms(self) -> float:
        return sum(f.ms for f in self.faults if isinstance(f, Stall))

    def delay_ms(self) -> float:
        return max([f.ms for f in self.faults if isinstance(f, Delay)] + [0.0])

    # -- checks ---------------------------------------------------------------------------
    def _robot(self, rid: str, what: str) -> None:
        if rid not in self.topology.ids:
            raise FaultError(f"{what}: robot {rid!r} is not in topology {self.topology.name!r}")

    def _round(self, r: int | None, what: str) -> None:
        if r is not None and r >= self.steps:
            raise FaultError(f"{what}: round {r} is past the last round ({self.steps - 1})")

    def _check(self, f: Fault) -> None:
        what = f.kind
        if isinstance(f, (Kill, Stall)):
            self._robot(f.robot, what)
            self._round(f.round, what)
        elif isinstance(f, Delay):
            self._robot(f.robot, what)
            self._round(f.from_round, what)
        elif isinstance(f, Drop):
            self._round(f.from_round, what)
            if f.link is not None:
                for end in f.link:
                    self._robot(end, what)
                if not self.topology.has_link(*f.link):
                    raise FaultError(f"drop: there is no link {f.link[0]}-{f.link[1]}")
            elif f.robot != EVERY:
                assert f.robot is not None
                self._robot(f.robot, what)
        elif isinstance(f, Partition):
            self._round(f.from_round, what)
            seen: set[str] = set()
            for g in f.groups:
                for rid in g:
                    self._robot(rid, what)
                    if rid in seen:
                        raise FaultError(f"partition: robot {rid!r} is in two groups")
                    seen.add(rid)

    # -- effects --------------------------------------------------------------------------
    def _until(self, until: int | None) -> int:
        """A fault without ``until`` ends with the model rounds (round T - 1 is the last)."""
        return self.steps if until is None else until

    def _hook(self, rid: str, **changes: Any) -> None:
        self.hooks[rid] = replace(self.hooks[rid], **changes)

    def _drop(
        self, k: int, receiver: str, sender: str, p: float, start: int, until: int | None
    ) -> None:
        rule = DropRule(sender, p, start, self._until(until))
        self._hook(receiver, drop=(*self.hooks[receiver].drop, rule))
        self.drop_rules.setdefault(k, []).append((receiver, rule))

    def credited_drops(
        self, k: int, injected: Mapping[str, Iterable[Sequence[Any]]]
    ) -> tuple[int, list[str]]:
        """(states dropped by fault k, its receivers that dropped any) from each receiver's
        logged injected drops ``[sender, round]`` (docs/protocol.md, round record)."""
        rules: dict[str, list[DropRule]] = {}  # by receiver, in the order they were made
        for receiver, rule in self.drop_rules.get(k, []):
            rules.setdefault(receiver, []).append(rule)
        total, receivers = 0, []
        for receiver, mine in rules.items():
            n = sum(
                1
                for sender, rnd in injected.get(receiver, [])
                if any(rule.applies(sender, rnd) for rule in mine)
            )
            if n:
                total += n
                receivers.append(receiver)
        return total, receivers

    def _apply(self, k: int, f: Fault) -> str:
        if isinstance(f, Kill):
            if f.round is not None:
                if self.hooks[f.robot].exit_at_round is not None:
                    raise FaultError(f"kill: robot {f.robot!r} is killed at two rounds")
                self._hook(f.robot, exit_at_round=f.round)
                return f"agent {f.robot} --exit-at-round {f.round}"
            self.actions.append(SignalAction(k, f.robot, "SIGKILL", time=f.time))
            return f"orchestrator SIGKILLs {f.robot} at t = {f.time} s"
        if isinstance(f, Stall):
            stalled = {a.robot for a in self.actions if a.signal == "SIGSTOP"}
            if f.robot in stalled:
                # one SIGCONT would end both: overlapping stalls cannot be composed by signals
                raise FaultError(f"stall: robot {f.robot!r} has two stalls (one per robot)")
            if f.round is not None:
                self._hook(f.robot, stop_at_round=f.round)
                self.actions.append(SignalAction(k, f.robot, "SIGSTOP", resume_ms=f.ms))
                return (
                    f"agent {f.robot} --stop-at-round {f.round}; orchestrator SIGCONTs it "
                    f"{f.ms:g} ms after it stops"
                )
            self.actions.append(SignalAction(k, f.robot, "SIGSTOP", time=f.time, resume_ms=f.ms))
            return f"orchestrator SIGSTOPs {f.robot} at t = {f.time} s, SIGCONT {f.ms:g} ms later"
        if isinstance(f, Delay):
            if self.hooks[f.robot].delay_ms is not None:
                raise FaultError(f"delay: robot {f.robot!r} is delayed twice (one hook each)")
            rule = DelayRule(f.ms, f.from_round, self._until(f.until_round))
            self._hook(f.robot, delay_ms=rule, delay_jitter_ms=f.jitter)
            jitter = f" --delay-jitter-ms {f.jitter:g}" if f.jitter else ""
            return f"agent {f.robot} --delay-ms {rule.to_text()}{jitter}"
        if isinstance(f, Drop):
            pairs: list[tuple[str, str]]
            if f.link is not None:
                a, b = f.link
                pairs = [(a, b), (b, a)]
            else:
                receivers = self.topology.ids if f.robot == EVERY else (str(f.robot),)
                pairs = [(r, s) for r in receivers for s in self.topology.neighbors(r)]
            for receiver, sender in pairs:
                self._drop(k, receiver, sender, f.p, f.from_round, f.until_round)
            return f"--drop on {len(pairs)} receiving end(s)"
        assert isinstance(f, Partition)
        groups = [set(g) for g in f.groups]
        rest = set(self.topology.ids) - set().union(*groups)
        if rest:
            groups.append(rest)
        if len(groups) < 2:
            raise FaultError("partition: needs at least two groups")
        side = {rid: i for i, g in enumerate(groups) for rid in g}
        cut = [(a, b) for a, b in self.topology.links if side[a] != side[b]]
        for a, b in cut:
            self._drop(k, a, b, 1.0, f.from_round, f.until_round)
            self._drop(k, b, a, 1.0, f.from_round, f.until_round)
        return f"--drop p=1 on both ends of {len(cut)} link(s) across the cut"


class Injector:
    """Sends the plan's signals at the right moment and records what fired when."""

    def __init__(
        self,
        plan: FaultSchedule,
        children: Mapping[str, Child],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.plan = plan
        self.children = children
        self.clock = clock
        self.t0: float | None = None
        self.fired: list[dict[str, Any]] = []
        self._todo = list(plan.actions)
        self._resume: list[tuple[float, SignalAction]] = []
        #: robots whose result is in (kept current by the runner): a time fault that falls
        #: due after its robot finished is reported as not fired, and no signal is sent
        self.finished: set[str] = set()

    def start(self, t0: float) -> None:
        self.t0 = t0

    def _record(self, action: SignalAction, event: str, now: float) -> None:
        assert self.t0 is not None
        self.fired.append(
            {
                "fault": action.fault,
                "robot": action.robot,
                "event": event,
                "by": "orchestrator",
                "time_s": round(now - self.t0, 6),
            }
        )

    def close(self) -> None:
        """The run is over: every time fault still waiting is reported as not fired."""
        if self.t0 is None:
            return
        now = self.clock()
        for action in self._todo:
            if action.time is not None:
                self._record(action, "not fired: the robot had finished before it was due", now)
                self.fired[-1]["not_fired"] = True
        self._todo = []

    @property
    def pending(self) -> bool:
        return bool(self._todo or self._resume)

    def tick(self) -> float | None:
        """Act on what is due; returns the next time (clock) something is due, or None."""
        if self.t0 is None:
            return None
        now = self.clock()
        wake: list[float] = []
        for action in list(self._todo):
            child = self.children.get(action.robot)
            if child is None or not child.running:
                self._todo.remove(action)
                if child is not None and action.time is not None:
                    self._record(action, "not fired: the robot had exited", now)
                    self.fired[-1]["not_fired"] = True
                continue
            if action.time is None:  # agent hook: resume once it is seen frozen
                if is_frozen(child.pid):
                    self._todo.remove(action)
                    self._record(action, "seen stopped", now)
                    self._resume.append((now + (action.resume_ms or 0) / 1000.0, action))
                else:
                    wake.append(now + 0.002)
                continue
            due = self.t0 + action.time
            if now < due:
                wake.append(due)
                continue
            self._todo.remove(action)
            if action.robot in self.finished:
                self._record(action, "not fired: the robot had finished its rounds", now)
                self.fired[-1]["not_fired"] = True
                continue
            if child.send(signal.Signals[action.signal]):
                self._record(action, action.signal, now)
                if action.resume_ms is not None:
                    self._resume.append((now + action.resume_ms / 1000.0, action))
        for due, action in list(self._resume):
            if now >= due:
                self._resume.remove((due, action))
                if self.children[action.robot].send(signal.SIGCONT):
                    self._record(action, "SIGCONT", now)
            else:
                wake.append(due)
        return min(wake) if wake else None
