"""The one place faults act: agent hook flags at spawn, and signals sent during the run.

kill  at round r   agent --exit-at-round r (it SIGKILLs itself at the start of round r)
kill  at time t    SIGKILL from the orchestrator t s after the start signal
stall at round r   agent --stop-at-round r (it SIGSTOPs itself); SIGCONT d ms after the
                   orchestrator sees it stopped
stall at time t    SIGSTOP t s after the start, SIGCONT d ms later
delay              agent --delay-ms D:R0:R1 [--delay-jitter-ms J] (its outgoing states)
drop               agent --drop FROM:P:R0:R1 (R1 inclusive) on the receiving end; a link
                   gets it on both ends
partition          --drop FROM:1:R0:R1 on both ends of every link across the cut
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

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


@dataclass
class FaultPlan:
    """Faults checked against a topology and T, turned into agent flags and signal actions."""

    faults: tuple[Fault, ...]
    topology: Topology
    steps: int
    flags: dict[str, list[str]] = field(default_factory=dict)
    actions: list[SignalAction] = field(default_factory=list)
    lines: list[str] = field(default_factory=list)
    #: per drop or partition fault (by index): its (receiver, sender, first, last) rules,
    #: rounds inclusive, so its effect can be credited to it from the receivers' logs
    drop_rules: dict[int, list[tuple[str, str, int, int]]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.flags = {rid: [] for rid in self.topology.ids}
        for k, fault in enumerate(self.faults):
            self._k = k
            self._check(fault)
            self.lines.append(f"[{k}] {fault.describe()}: {self._apply(k, fault)}")
        remote = sorted(self.signalled() & self.topology.remote())
        if remote:
            raise FaultError(
                f"robot(s) {remote} run on other hosts: the orchestrator cannot signal them"
            )

    def agent_flags(self, robot: str) -> list[str]:
        """The hook flags robot ``robot`` is started with."""
        return list(self.flags.get(robot, []))

    def signalled(self) -> set[str]:
        """Robots the orchestrator may signal during the run (they must be local)."""
        return {a.robot for a in self.actions}

    def doomed(self) -> set[str]:
        """Robots a kill fault takes out of the team."""
        return {f.robot for f in self.faults if isinstance(f, Kill)}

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
            self._round(f.start, what)
        elif isinstance(f, Drop):
            self._round(f.start, what)
            if f.link is not None:
                for end in f.link:
                    self._robot(end, what)
                if not self.topology.has_link(*f.link):
                    raise FaultError(f"drop: there is no link {f.link[0]}-{f.link[1]}")
            elif f.robot != EVERY:
                assert f.robot is not None
                self._robot(f.robot, what)
        elif isinstance(f, Partition):
            self._round(f.start, what)
            seen: set[str] = set()
            for g in f.groups:
                for rid in g:
                    self._robot(rid, what)
                    if rid in seen:
                        raise FaultError(f"partition: robot {rid!r} is in two groups")
                    seen.add(rid)

    # -- effects --------------------------------------------------------------------------
    def _drop(self, receiver: str, sender: str, p: float, start: int, until: int | None) -> str:
        last = self.steps - 1 if until is None else until - 1
        flag = f"{sender}:{p:g}:{start}:{last}"
        self.flags[receiver] += ["--drop", flag]
        self.drop_rules.setdefault(self._k, []).append((receiver, sender, start, last))
        return flag

    def credited_drops(
        self, k: int, injected: Mapping[str, Iterable[Sequence[Any]]]
    ) -> tuple[int, list[str]]:
        """(states dropped by fault k, its receivers that dropped any) from each receiver's
        logged injected drops ``[sender, round]`` (docs/protocol.md, round record)."""
        total, receivers = 0, []
        for receiver in dict.fromkeys(r for r, _, _, _ in self.drop_rules.get(k, [])):
            rules = [(s, a, b) for r, s, a, b in self.drop_rules[k] if r == receiver]
            n = sum(
                1
                for sender, rnd in injected.get(receiver, [])
                if any(sender == s and a <= rnd <= b for s, a, b in rules)
            )
            if n:
                total += n
                receivers.append(receiver)
        return total, receivers

    def _apply(self, k: int, f: Fault) -> str:
        if isinstance(f, Kill):
            if f.round is not None:
                if "--exit-at-round" in self.flags[f.robot]:
                    raise FaultError(f"kill: robot {f.robot!r} is killed at two rounds")
                self.flags[f.robot] += ["--exit-at-round", str(f.round)]
                return f"agent {f.robot} --exit-at-round {f.round}"
            self.actions.append(SignalAction(k, f.robot, "SIGKILL", time=f.time))
            return f"orchestrator SIGKILLs {f.robot} at t = {f.time} s"
        if isinstance(f, Stall):
            stalled = {a.robot for a in self.actions if a.signal == "SIGSTOP"}
            if f.robot in stalled:
                # one SIGCONT would end both: overlapping stalls cannot be composed by signals
                raise FaultError(f"stall: robot {f.robot!r} has two stalls (one per robot)")
            if f.round is not None:
                if "--stop-at-round" in self.flags[f.robot]:
                    raise FaultError(f"stall: robot {f.robot!r} has two stalls at a round")
                self.flags[f.robot] += ["--stop-at-round", str(f.round)]
                self.actions.append(SignalAction(k, f.robot, "SIGSTOP", resume_ms=f.ms))
                return (
                    f"agent {f.robot} --stop-at-round {f.round}; orchestrator SIGCONTs it "
                    f"{f.ms:g} ms after it stops"
                )
            self.actions.append(SignalAction(k, f.robot, "SIGSTOP", time=f.time, resume_ms=f.ms))
            return f"orchestrator SIGSTOPs {f.robot} at t = {f.time} s, SIGCONT {f.ms:g} ms later"
        if isinstance(f, Delay):
            if "--delay-ms" in self.flags[f.robot]:
                raise FaultError(f"delay: robot {f.robot!r} is delayed twice (one hook each)")
            last = self.steps - 1 if f.until is None else f.until - 1
            flags = ["--delay-ms", f"{f.ms:g}:{f.start}:{last}"]
            if f.jitter:
                flags += ["--delay-jitter-ms", f"{f.jitter:g}"]
            self.flags[f.robot] += flags
            return f"agent {f.robot} {' '.join(flags)}"
        if isinstance(f, Drop):
            pairs: list[tuple[str, str]]
            if f.link is not None:
                a, b = f.link
                pairs = [(a, b), (b, a)]
            else:
                receivers = self.topology.ids if f.robot == EVERY else (str(f.robot),)
                pairs = [(r, s) for r in receivers for s in self.topology.neighbors(r)]
            for receiver, sender in pairs:
                self._drop(receiver, sender, f.p, f.start, f.until)
            return f"--drop on {len(pairs)} receiving end(s)"
        assert isinstance(f, Partition)
        groups = [set(g) for g in f.groups]
        rest = set(self.topology.ids) - set().union(*groups)
        if rest:
            groups.append(rest)
        if len(groups) < 2:
            raise FaultError("partition: needs at least two groups")
        side = {rid: k for k, g in enumerate(groups) for rid in g}
        cut = [(a, b) for a, b in self.topology.links if side[a] != side[b]]
        for a, b in cut:
            self._drop(a, b, 1.0, f.start, f.until)
            self._drop(b, a, 1.0, f.start, f.until)
        return f"--drop p=1 on both ends of {len(cut)} link(s) across the cut"


class Injector:
    """Sends the plan's signals at the right moment and records what fired when."""

    def __init__(
        self,
        plan: FaultPlan,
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
