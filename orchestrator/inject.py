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
                   (by=network: a link-down of every link across the cut)
link-down          NetAction "down": ip link set down on both ends (--netns), back up after
link-rate          NetAction "rate": a tbf qdisc on both ends, removed after
link-delay, -loss  NetAction "impair": the relay's delay / loss on the link (its taps)

A network action in rounds acts at a time: round r of a run with period P begins r * P after
the start, so the orchestrator acts at (r - 1/2) * P (r = 0: before the start signal), when
round r - 1's states have crossed and round r's are not yet sent. In seconds it acts at
``from_s``/``until_s`` after the start signal.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from agent.config import AgentConfig
from agent.faults import DelayRule, DropRule
from orchestrator.faults import (
    EVERY,
    LINK_KINDS,
    Delay,
    Drop,
    Fault,
    FaultError,
    Kill,
    LinkDelay,
    LinkDown,
    LinkLoss,
    LinkRate,
    Partition,
    Stall,
)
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
class NetAction:
    """A change of the network itself (--netns), on for a span and then undone."""

    fault: int
    what: str  # "down", "rate" or "impair"
    links: tuple[tuple[str, str], ...]
    from_round: int | None = None  # rounds (need a period) ...
    until_round: int | None = None
    from_s: float | None = None  # ... or seconds after the start signal
    until_s: float | None = None
    rate: str | None = None
    delay_ms: float = 0.0
    jitter_ms: float = 0.0
    loss: float = 0.0

    @property
    def in_rounds(self) -> bool:
        return self.from_round is not None or self.until_round is not None

    def times(self, period_s: float, steps: int) -> tuple[float, float | None]:
        """(on, off) in seconds after the start signal (off None: to the end)."""
        if self.in_rounds:
            start = self.from_round or 0
            until = steps if self.until_round is None else self.until_round
            on = 0.0 if start == 0 else (start - 0.5) * period_s
            return on, (until - 0.5) * period_s
        return self.from_s or 0.0, self.until_s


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
    #: changes of the network itself (--netns): link state, rate, the relay's delay and loss
    net: list[NetAction] = field(default_factory=list)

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

    def relayed(self) -> set[tuple[str, str]]:
        """Links that need the relay (a delay or loss on them), as in the topology."""
        return {link for a in self.net if a.what == "impair" for link in a.links}

    def check_network(self, netns: bool, period_ms: float) -> None:
        """Faults of the network need --netns, and rounds need a period (FaultError)."""
        for a in self.net:
            kind = self.faults[a.fault].kind
            if not netns:
                raise FaultError(
                    f"{kind} changes the network itself: it needs --netns (one network "
                    "namespace per robot, root), or use --drop / --delay in the agents"
                )
            if a.in_rounds and not period_ms:
                raise FaultError(
                    f"{kind} by round needs --period-ms (the orchestrator acts at the "
                    "rounds' known times), or give from_s/until_s seconds"
                )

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
        if isinstance(f, LINK_KINDS):
            self._round(f.from_round, what)
            if f.link != EVERY:
                for end in f.link:
                    self._robot(end, what)
                if not self.topology.has_link(*f.link):
                    raise FaultError(f"{what}: there is no link {f.link[0]}-{f.link[1]}")
            return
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

    def _links(self, link: tuple[str, str] | str) -> tuple[tuple[str, str], ...]:
        """The topology's links a link fault names (as the topology orders their ends)."""
        if isinstance(link, str):  # EVERY
            return tuple(self.topology.links)
        a, b = link
        return tuple(x for x in self.topology.links if set(x) == {a, b})

    def _net(self, k: int, f: Fault) -> str:
        assert isinstance(f, LINK_KINDS)
        links = self._links(f.link)
        if isinstance(f, LinkRate):  # one qdisc per link: spans would not compose
            shaped = {link for a in self.net if a.what == "rate" for link in a.links}
            if shaped & set(links):
                raise FaultError("link-rate: a link has two link-rate faults (one per link)")
        where = f"{len(links)} link(s)"
        span = NetAction(k, "down", links, f.from_round, f.until_round, f.from_s, f.until_s)
        if isinstance(f, LinkDown):
            self.net.append(span)
            return f"ip link set down on both ends of {where}, up again after"
        if isinstance(f, LinkRate):
            self.net.append(replace(span, what="rate", rate=f.rate))
            return f"tbf qdisc (rate {f.rate}) on both ends of {where}, removed after"
        if isinstance(f, LinkDelay):
            self.net.append(replace(span, what="impair", delay_ms=f.ms, jitter_ms=f.jitter))
            return f"the relay holds packets {f.ms:g} ms on {where} (tap devices)"
        assert isinstance(f, LinkLoss)
        self.net.append(replace(span, what="impair", loss=f.p))
        return f"the relay loses IP packets with p = {f.p:g} on {where} (tap devices)"

    def _apply(self, k: int, f: Fault) -> str:
        if isinstance(f, LINK_KINDS):
            return self._net(k, f)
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
        if f.by == "network":
            self.net.append(NetAction(k, "down", tuple(cut), f.from_round, f.until_round))
            return f"ip link set down on both ends of {len(cut)} link(s) across the cut"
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


class NetInjector:
    """Acts the schedule's network actions at their times (see the module docstring) on a
    network with ``set_link(a, b, up)``, ``set_rate(a, b, rate | None)`` and ``impair(a, b,
    delay_ms, jitter_ms, loss)``. Each link's state is recomputed from the actions on at
    that moment: down while any down action is on, the rate of its rate action, the sum of
    the delays and the combined loss of its impair actions."""

    def __init__(self, plan: FaultSchedule, net: Any, period_s: float) -> None:
        self.plan, self.net = plan, net
        self.events: list[tuple[float, int, NetAction, bool]] = []
        for n, action in enumerate(plan.net):
            on, off = action.times(period_s, plan.steps)
            self.events.append((on, n, action, True))
            if off is not None:
                self.events.append((off, n, action, False))
        self.events.sort(key=lambda e: (e[0], not e[3], e[1]))
        self.active: set[int] = set()
        self.fired: list[dict[str, Any]] = []
        self.errors: list[str] = []

    def next_due(self) -> float | None:
        return self.events[0][0] if self.events else None

    def _state(self, link: tuple[str, str]) -> tuple[bool, str | None, float, float, float]:
        on = [a for n, a in enumerate(self.plan.net) if n in self.active and link in a.links]
        down = any(a.what == "down" for a in on)
        rate = next((a.rate for a in on if a.what == "rate"), None)
        imp = [a for a in on if a.what == "impair"]
        keep = 1.0
        for a in imp:
            keep *= 1.0 - a.loss
        delay = sum(a.delay_ms for a in imp)
        return down, rate, delay, sum(a.jitter_ms for a in imp), 1.0 - keep

    def due(self, t: float) -> None:
        """Act on every event due at ``t`` seconds after the start signal."""
        while self.events and self.events[0][0] <= t:
            _, n, action, turn_on = self.events.pop(0)
            before = {link: self._state(link) for link in action.links}
            (self.active.add if turn_on else self.active.discard)(n)
            try:
                for link in action.links:
                    self._set(link, before[link], self._state(link))
            except Exception as exc:  # noqa: BLE001 - recorded, the run goes on
                self.errors.append(str(exc).splitlines()[0] if str(exc) else repr(exc))
            what = {"down": "down", "rate": "shaped", "impair": "impaired"}[action.what]
            event = f"{len(action.links)} link(s) {what}" if turn_on else "undone"
            self.fired.append(
                {
                    "fault": action.fault,
                    "event": event,
                    "by": "network",
                    "time_s": round(t, 6),
                    "links": [list(link) for link in action.links],
                }
            )

    def _set(self, link: tuple[str, str], old: tuple, new: tuple) -> None:
        a, b = link
        if old[0] != new[0]:
            self.net.set_link(a, b, not new[0])
        if old[1] != new[1]:
            self.net.set_rate(a, b, new[1])
        if old[2:] != new[2:]:
            self.net.impair(a, b, *new[2:])

    def close(self, t: float) -> None:
        """The run ended: events not reached are recorded as such."""
        for _, _, action, turn_on in self.events:
            self.fired.append(
                {
                    "fault": action.fault,
                    "event": "not reached: the run ended first"
                    if turn_on
                    else "never undone (the run ended first)",
                    "by": "network",
                    "time_s": round(t, 6),
                    "not_fired": turn_on,
                }
            )
        self.events = []
