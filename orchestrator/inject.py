"""Where faults act: agent hooks at spawn, signals and network changes during the run.

`FaultSchedule` turns (faults, topology, T) into data, each fault through its kind's
``apply`` (orchestrator/faults.py) on the schedule's primitives (`FaultSchedule.hook`,
``signal``, ``drop``, ``net_action``): per robot the `Hooks` its `AgentConfig` gets
(agent/faults.py rules, no flag strings), the signals the orchestrator sends, the network's
actions, and per fault the rules it owns (so its effect is credited to it). `Injector`
acts on the timed ones from a timer thread of its own. Round ranges are half-open
everywhere, ``from_round`` .. ``until_round`` - 1 (agent/faults.py); a fault without
``until`` lasts to the last model round, T - 1 (the agreement rounds after it are not
affected). What the registered kinds become:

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

import os
import signal
import threading
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from agent.config import AgentConfig
from agent.faults import DelayRule, DropRule
from orchestrator.faults import Fault, FaultError, count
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
    #: per drop or partition fault (by index): its (receiver, index of the rule in that
    #: receiver's ``drop`` hooks) pairs, so its effect can be credited to it from the
    #: receivers' logs
    drop_rules: dict[int, list[tuple[str, int]]] = field(default_factory=dict)
    #: changes of the network itself (--netns): link state, rate, the relay's delay and loss
    net: list[NetAction] = field(default_factory=list)

    def __post_init__(self) -> None:
        self.hooks = {rid: Hooks() for rid in self.topology.ids}
        for k, fault in enumerate(self.faults):
            fault.check(self)
            self.lines.append(f"[{k}] {fault.describe()}: {fault.apply(self, k)}")
        remote = sorted(self.signalled() & self.topology.remote())
        if remote:
            raise FaultError(
                f"robot(s) {remote} run on other hosts: the orchestrator cannot signal them"
            )

    def signalled(self) -> set[str]:
        """Robots the orchestrator may signal during the run (they must be local)."""
        return {a.robot for a in self.actions}

    def doomed(self) -> set[str]:
        """Robots a fault takes out of the team (a kill)."""
        return set().union(*(f.doomed() for f in self.faults))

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
        return sum(f.stall_ms() for f in self.faults)

    def delay_ms(self) -> float:
        return max([f.round_delay_ms() for f in self.faults] + [0.0])

    # -- what a fault kind's check and apply use (orchestrator/faults.py) -----------------
    def check_robot(self, rid: str, what: str) -> None:
        if rid not in self.topology.ids:
            raise FaultError(f"{what}: robot {rid!r} is not in topology {self.topology.name!r}")

    def check_round(self, r: int | None, what: str) -> None:
        if r is not None and r >= self.steps:
            raise FaultError(f"{what}: round {r} is past the last round ({self.steps - 1})")

    def check_link(self, link: tuple[str, str], what: str) -> None:
        for end in link:
            self.check_robot(end, what)
        if not self.topology.has_link(*link):
            raise FaultError(f"{what}: there is no link {link[0]}-{link[1]}")

    def until(self, until: int | None) -> int:
        """A fault without ``until`` ends with the model rounds (round T - 1 is the last)."""
        return self.steps if until is None else until

    def hook(self, rid: str, **changes: Any) -> None:
        """Change robot ``rid``'s hooks (fields of `Hooks`)."""
        self.hooks[rid] = replace(self.hooks[rid], **changes)

    def signal(
        self,
        k: int,
        robot: str,
        sig: str,
        time: float | None = None,
        resume_ms: float | None = None,
    ) -> None:
        """The orchestrator signals ``robot`` for fault ``k`` (see `SignalAction`)."""
        self.actions.append(SignalAction(k, robot, sig, time=time, resume_ms=resume_ms))

    def drop(
        self, k: int, receiver: str, sender: str, p: float, start: int, until: int | None
    ) -> None:
        """``receiver`` drops ``sender``'s states with probability ``p`` for fault ``k``."""
        rule = DropRule(sender, p, start, self.until(until))
        self.drop_rules.setdefault(k, []).append((receiver, len(self.hooks[receiver].drop)))
        self.hook(receiver, drop=(*self.hooks[receiver].drop, rule))

    def net_action(
        self,
        k: int,
        what: str,
        links: tuple[tuple[str, str], ...],
        from_round: int | None = None,
        until_round: int | None = None,
        from_s: float | None = None,
        until_s: float | None = None,
        **values: Any,
    ) -> None:
        """A change of the network for fault ``k`` (see `NetAction`)."""
        self.net.append(
            NetAction(k, what, links, from_round, until_round, from_s, until_s, **values)
        )

    def links(self, link: tuple[str, str] | str) -> tuple[tuple[str, str], ...]:
        """The topology's links a link fault names (as the topology orders their ends)."""
        if isinstance(link, str):  # EVERY
            return tuple(self.topology.links)
        a, b = link
        return tuple(x for x in self.topology.links if set(x) == {a, b})

    # -- the accounting of drops --------------------------------------------------------
    def credited_drops(
        self, k: int, injected: Mapping[str, Iterable[Sequence[Any]]]
    ) -> tuple[int, list[str]]:
        """(states dropped by fault k, its receivers that dropped any) from each receiver's
        logged injected drops ``[sender, round, rules]`` (docs/protocol.md, round record):
        a drop counts for fault k where one of k's rules at that receiver is among the
        rules that dropped it (every rule whose p exceeds the state's one coin)."""
        mine: dict[str, set[int]] = {}  # receiver -> the indices of k's rules there
        for receiver, index in self.drop_rules.get(k, []):
            mine.setdefault(receiver, set()).add(index)
        total, receivers = 0, []
        for receiver, indices in mine.items():
            rules = self.hooks[receiver].drop
            n = 0
            for entry in injected.get(receiver, []):
                sender, rnd = entry[0], entry[1]
                hit = entry[2] if len(entry) > 2 and entry[2] is not None else None
                if hit is None:  # a log without the rules: every rule that covers it
                    hit = [i for i, r in enumerate(rules) if r.applies(sender, rnd)]
                n += any(i in indices for i in hit)
            if n:
                total += n
                receivers.append(receiver)
        return total, receivers


class Injector:
    """Sends the plan's signals at the right moment and records what fired when (and how
    late: ``lag_s``, the time it acted less the time it was due).

    `start` starts a timer thread of its own that acts on every timed fault, the robots'
    signals and the network's actions (a `NetInjector` given to `start`), so the runner's
    spawning, collecting and reporting cannot delay them; it sleeps until the next one is
    due (or 2 ms while it watches for a self-stopped robot), at the real-time priority
    SCHED_FIFO 1 where the process may (root): then the robots' rounds, which saturate the
    cores of a big team, do not delay it either (docs/orchestrator.md: the lag measured).
    `tick` does one pass (under a lock: a test may drive it by hand). `close` stops it."""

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
        self.net: NetInjector | None = None
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        #: whether the timer thread runs at a real-time priority (SCHED_FIFO 1)
        self.realtime = False

    def start(self, t0: float, thread: bool = True, net: NetInjector | None = None) -> None:
        """The start signal went at ``t0`` (clock): the faults' clock starts; with
        ``thread``, the timer thread acts on them from now on."""
        self.t0, self.net = t0, net
        if thread and (self._todo or (net is not None and net.events)):
            self._thread = threading.Thread(target=self._run, name="fault-timer", daemon=True)
            self._thread.start()

    def _run(self) -> None:
        try:  # where allowed (root, or an RLIMIT_RTPRIO): no busy robot delays this thread
            # this thread only; what it starts (the network's ip and tc) runs at normal priority
            policy = os.SCHED_FIFO | getattr(os, "SCHED_RESET_ON_FORK", 0)
            os.sched_setscheduler(0, policy, os.sched_param(1))
            self.realtime = True
        except (OSError, AttributeError):
            self.realtime = False
        while not self._stop.is_set():
            wake = self.tick()
            if wake is None and not self.pending and (self.net is None or not self.net.events):
                return
            pause = 0.05 if wake is None else wake - self.clock()
            self._stop.wait(min(max(pause, 0.0002), 0.05))  # never a busy loop

    def _record(
        self, action: SignalAction, event: str, now: float, due: float | None = None
    ) -> dict[str, Any]:
        assert self.t0 is not None
        rec: dict[str, Any] = {
            "fault": action.fault,
            "robot": action.robot,
            "event": event,
            "by": "orchestrator",
            "time_s": round(now - self.t0, 6),
        }
        if due is not None:
            rec["lag_s"] = round(max(0.0, now - due), 6)
        self.fired.append(rec)
        return rec

    def close(self) -> None:
        """The run is over: the timer thread stops, and every time fault still waiting is
        reported as not fired."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self.t0 is None:
            return
        with self._lock:
            now = self.clock()
            for action in self._todo:
                if action.time is not None:
                    why = "not fired: the robot had finished before it was due"
                    self._record(action, why, now)["not_fired"] = True
            self._todo = []

    @property
    def pending(self) -> bool:
        """A signal still to send (under the lock: `tick` takes an action off the list before
        it queues the action's SIGCONT, and a reader between the two saw nothing pending)."""
        with self._lock:
            return bool(self._todo or self._resume)

    def tick(self) -> float | None:
        """Act on what is due; returns the next time (clock) something is due, or None."""
        if self.t0 is None:
            return None
        with self._lock:
            wake = self._signals()
            if self.net is not None:
                self.net.due(self.clock() - self.t0)
                nxt = self.net.next_due()
                if nxt is not None:
                    wake.append(self.t0 + nxt)
        return min(wake) if wake else None

    def _signals(self) -> list[float]:
        assert self.t0 is not None
        now = self.clock()
        wake: list[float] = []
        for action in list(self._todo):
            child = self.children.get(action.robot)
            if child is None or not child.running:
                self._todo.remove(action)
                if child is not None and action.time is not None:
                    why = "not fired: the robot had exited"
                    self._record(action, why, now)["not_fired"] = True
                continue
            if action.time is None:  # agent hook: resume once it is seen frozen
                if child.frozen:
                    seen = self.clock()  # after the check: never before it stopped
                    self._todo.remove(action)
                    self._record(action, "seen stopped", seen)
                    self._resume.append((seen + (action.resume_ms or 0) / 1000.0, action))
                else:
                    wake.append(now + 0.002)
                continue
            due = self.t0 + action.time
            if now < due:
                wake.append(due)
                continue
            self._todo.remove(action)
            if action.robot in self.finished:
                why = "not fired: the robot had finished its rounds"
                self._record(action, why, now)["not_fired"] = True
                continue
            now = self.clock()  # the moment it is sent
            if child.send(signal.Signals[action.signal]):
                self._record(action, action.signal, now, due)
                if action.resume_ms is not None:
                    self._resume.append((now + action.resume_ms / 1000.0, action))
        for due, action in list(self._resume):
            now = self.clock()
            if now >= due:
                self._resume.remove((due, action))
                if self.children[action.robot].send(signal.SIGCONT):
                    self._record(action, "SIGCONT", now, due)
            else:
                wake.append(due)
        return wake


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
            due, n, action, turn_on = self.events.pop(0)
            before = {link: self._state(link) for link in action.links}
            (self.active.add if turn_on else self.active.discard)(n)
            try:
                for link in action.links:
                    self._set(link, before[link], self._state(link))
            except Exception as exc:  # noqa: BLE001 - recorded, the run goes on
                self.errors.append(str(exc).splitlines()[0] if str(exc) else repr(exc))
            what = {"down": "down", "rate": "shaped", "impair": "impaired"}[action.what]
            event = f"{count(len(action.links), 'link')} {what}" if turn_on else "undone"
            self.fired.append(
                {
                    "fault": action.fault,
                    "event": event,
                    "by": "network",
                    "time_s": round(t, 6),
                    "lag_s": round(max(0.0, t - due), 6),
                    "links": [list(link) for link in action.links],
                    **({"on": True} if turn_on else {}),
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
