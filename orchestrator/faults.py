"""Faults as data: one declaration per fault kind, parsed from CLI flags, a scenario file or
the Python API.

One vocabulary for all three (the keys of a scenario entry are the ``key=value`` pairs of
the flag, and the keyword arguments of the `Team` method)::

    --kill      robot=3,round=2          {"kind": "kill", "robot": 3, "round": 2}
    --kill      robot=3,time=1.5         SIGKILL 1.5 s after the start signal
    --stall     robot=3,round=2,ms=800   SIGSTOP at round 2, SIGCONT 800 ms later
    --delay     robot=3,ms=20[,jitter=5][,from=1][,until=5]   robot 3's outgoing states
    --drop      robot=3,p=0.2[,from=..][,until=..]    robot 3's inputs ("*" = every robot)
    --drop      link=3:4,p=20%                        both directions of one link
    --partition groups=0:1:2/3:4:5,from=3[,until=6]   p = 1 on every link across the cut
                [,by=network]                         (--netns: the cut links taken down)
    --link-down  link=3:4|*[,from=R][,until=R]        the network itself (--netns, root):
    --link-rate  link=3:4|*,rate=1mbit[,...]          link state, a tbf qdisc, and the
    --link-delay link=3:4|*,ms=D[,jitter=J][,...]     relay's delay and loss of packets
    --link-loss  link=3:4|*,p=P[,...]                 (orchestrator/netns/relay.py)

A link fault lasts from round ``from`` to ``until`` (rounds need ``--period-ms``: the
orchestrator acts at known times, half a period before the round) or from ``from_s`` to
``until_s`` seconds after the start signal; with neither, the whole run.

Rounds are 0-based; ``from`` is the first affected round, ``until`` the first round no
longer affected (default: the end of the run, so every fault ends by itself). A kill is
permanent; a stall lasts ``ms``. Robots left out of ``groups`` form one more group. A hold
(``ms``, ``jitter``) is at most `MAX_MS` (one hour), a time at most `MAX_S` (one day).

**A fault kind is one class** below, registered with `@register`: its fields (each made by
`key`: the converter that checks a flag's or a file's value, and a help line), ``kind`` (the
flag ``--kind`` and the scenario's ``"kind"``), ``usage`` and ``help`` (the flag's help),
``api`` (the `orchestrator.Team` method; default the kind with ``_`` for ``-``),
``example`` (a flag value, for the docs and the tests), and its methods: ``validate``
(checks across keys), ``check`` (does it fit the team), ``apply`` (the mechanism: the
hooks, signals or network actions it becomes, on an `orchestrator.inject.FaultSchedule`),
``credit`` (the accounting: what it did, from the run's record, on an
`orchestrator.results.assemble.Credit`), and where they apply ``doomed``, ``stall_ms``,
``round_delay_ms`` and ``cut_at_end`` (robots it removes, time it adds to the run or a
round, links it still cuts at the end). The CLI flags (`add_arguments`, `from_args`), the
scenario loader, the injector, the summary, the scoring and the Python API are all made
from `KINDS`.
"""

from __future__ import annotations

import argparse
import json
import math
import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import MISSING, Field, dataclass, fields
from dataclasses import field as _field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, TypeVar

from agent.faults import DelayRule
from agent.files import read_json_file
from agent.keys import is_id

if TYPE_CHECKING:
    from orchestrator.topology import Topology

EVERY = "*"
#: the longest hold a fault may ask for (a stall, a delay, its jitter), in ms: one hour
MAX_MS = 3_600_000.0
#: the latest time a fault may name (``time``, ``from_s``, ``until_s``), in s: one day
MAX_S = 86_400.0


class FaultError(ValueError):
    """A fault that cannot be parsed or applied; the message is one line."""


# -- value converters: (value from a flag, a file or the API, the key as the user wrote it) --
Converter = Callable[[Any, str], Any]


def _robot(value: Any, key: str, allow_every: bool = False) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise FaultError(f"{key}={value!r} is not a robot id")
    rid = str(value).strip()
    if allow_every and rid == EVERY:
        return rid
    if not is_id(rid):
        raise FaultError(f"{key}={rid!r} is not a robot id")
    return rid


def robot_id(value: Any, key: str) -> str:
    """A robot id."""
    return _robot(value, key)


def robot_or_every(value: Any, key: str) -> str:
    """A robot id or ``*`` (every robot)."""
    return _robot(value, key, allow_every=True)


def _ids(value: Any, key: str) -> tuple[str, ...]:
    parts = value.split(":") if isinstance(value, str) else value
    if isinstance(parts, Iterable) and not isinstance(parts, (str, bytes, Mapping)):
        parts = list(parts)
    if not isinstance(parts, list) or not parts:
        raise FaultError(f"{key}={value!r}: expected robot ids separated by ':'")
    return tuple(_robot(p, key) for p in parts)


def link_pair(value: Any, key: str) -> tuple[str, str]:
    """Two robot ids, ``A:B`` (or a pair)."""
    ends = _ids(value, key)
    if len(ends) != 2:
        raise FaultError(f"{key}={value!r}: expected two robot ids, such as 3:4")
    return ends[0], ends[1]


def link_or_every(value: Any, key: str) -> tuple[str, str] | str:
    """Two robot ids, or ``*`` (every link)."""
    return EVERY if value == EVERY else link_pair(value, key)


def groups_of_ids(value: Any, key: str) -> tuple[tuple[str, ...], ...]:
    """Groups of robot ids, ``0:1:2/3:4`` (or a list of lists)."""
    raw = value.split("/") if isinstance(value, str) else value
    if isinstance(raw, Iterable) and not isinstance(raw, (str, bytes, Mapping)):
        raw = list(raw)
    if not isinstance(raw, list) or not raw:
        raise FaultError(f"{key}={value!r}: expected groups such as 0:1:2/3:4:5")
    return tuple(_ids(g, key) for g in raw)


def _number(value: Any, key: str, percent: bool = False, unit: str = "") -> float:
    text = value.strip() if isinstance(value, str) else value
    scale = 1.0
    if percent and isinstance(text, str) and text.endswith("%"):
        text, scale = text[:-1], 0.01
    if unit and isinstance(text, str) and text.endswith(unit):
        text = text[: -len(unit)]
    try:
        number = float(text) * scale
    except (TypeError, ValueError):
        raise FaultError(f"{key}={value!r} is not a number") from None
    if isinstance(value, bool) or not math.isfinite(number):
        raise FaultError(f"{key}={value!r} is not a number")
    return number


def round_number(value: Any, key: str) -> int:
    """A round, an integer >= 0."""
    number = _number(value, key)
    if number != int(number) or number < 0:
        raise FaultError(f"{key}={value!r} must be a round number (an integer >= 0)")
    return int(number)


def seconds(value: Any, key: str) -> float:
    """Seconds after the start signal, 0 .. `MAX_S` (an ``s`` suffix allowed)."""
    number = _number(value, key, unit="s")
    if number < 0:
        raise FaultError(f"{key}={value!r} must be >= 0")
    if number > MAX_S:
        raise FaultError(f"{key}={value!r} is too late: at most {MAX_S:.0f} s (a day)")
    return number


def _millis(value: Any, key: str, positive: bool) -> float:
    number = _number(value, key, unit="ms")
    if number < 0 or (positive and number == 0):
        raise FaultError(f"{key}={value!r} must be positive")
    if number > MAX_MS:
        raise FaultError(f"{key}={value!r} is too long: at most {MAX_MS:.0f} ms (an hour)")
    return number


def hold_ms(value: Any, key: str) -> float:
    """Milliseconds > 0, at most `MAX_MS` (an ``ms`` suffix allowed)."""
    return _millis(value, key, positive=True)


def jitter_ms(value: Any, key: str) -> float:
    """Milliseconds >= 0, at most `MAX_MS`."""
    return _millis(value, key, positive=False)


def probability(value: Any, key: str) -> float:
    """A probability in [0, 1], or a percentage (``20%``)."""
    p = _number(value, key, percent=True)
    if not 0.0 <= p <= 1.0:
        raise FaultError(f"{key}={value!r} must be a probability in [0, 1] (or a percentage)")
    return p


#: a tc rate: a number and a unit (bit, kbit, mbit, gbit, bps, kbps, mbps, gbps)
RATE_PATTERN = re.compile(r"^[0-9]+(\.[0-9]+)?([kmg]?bit|[kmg]?bps)$")


def tc_rate(value: Any, key: str) -> str:
    """A rate in tc's units: 1mbit, 500kbit, 2mbps."""
    text = str(value).strip().lower()
    if not RATE_PATTERN.fullmatch(text) or float(re.sub(r"[a-z]+$", "", text)) <= 0:
        raise FaultError(f"{key}={value!r}: expected a rate such as 1mbit, 500kbit, 2mbps")
    return text


def one_of(*choices: str) -> Converter:
    """One of ``choices``."""

    def convert(value: Any, key: str) -> str:
        if value not in choices:
            raise FaultError(f"{key}={value!r}: expected one of {', '.join(choices)}")
        return str(value)

    return convert


def count(n: int, one: str, many: str | None = None) -> str:
    """``1 link``, ``2 links``: a number and its noun in proper English."""
    return f"{n} {one if n == 1 else many or one + 's'}"


def key(
    convert: Converter,
    help: str,
    default: Any = MISSING,
    name: str | None = None,
    required: bool | None = None,
) -> Any:
    """A fault field: ``convert`` checks a value (a flag's string or a JSON value), ``help``
    says what it is, ``name`` is its key where it differs from the field (``from``: a Python
    keyword). ``required`` defaults to "has no default" (a field that follows defaulted ones
    gives a placeholder default and ``required=True``)."""
    meta = {
        "convert": convert,
        "help": help,
        "key": name,
        "required": default is MISSING if required is None else required,
    }
    return _field(default=default, metadata=meta)


def _key_name(f: Field[Any]) -> str:
    return f.metadata.get("key") or f.name


# -- what a kind's methods act on (implemented by inject.py and assemble.py) ---------------
class FaultSchedule(Protocol):
    """The plan being made (orchestrator/inject.py `FaultSchedule`), as ``check`` and
    ``apply`` see it."""

    @property
    def topology(self) -> Topology: ...
    @property
    def hooks(self) -> Mapping[str, Any]: ...  # robot -> its inject.Hooks
    @property
    def actions(self) -> Sequence[Any]: ...  # the orchestrator's signals (SignalAction)
    @property
    def net(self) -> Sequence[Any]: ...  # the network's actions so far (NetAction)

    def check_robot(self, rid: str, what: str) -> None: ...
    def check_round(self, r: int | None, what: str) -> None: ...
    def check_link(self, link: tuple[str, str], what: str) -> None: ...
    def until(self, until: int | None) -> int: ...
    def hook(self, rid: str, **changes: Any) -> None: ...
    def signal(
        self, k: int, robot: str, sig: str, time: float | None = ..., resume_ms: float | None = ...
    ) -> None: ...
    def drop(
        self, k: int, receiver: str, sender: str, p: float, start: int, until: int | None
    ) -> None: ...
    def net_action(
        self,
        k: int,
        what: str,
        links: tuple[tuple[str, str], ...],
        from_round: int | None = ...,
        until_round: int | None = ...,
        from_s: float | None = ...,
        until_s: float | None = ...,
        **values: Any,
    ) -> None: ...
    def links(self, link: tuple[str, str] | str) -> tuple[tuple[str, str], ...]: ...


class Credit(Protocol):
    """The run's record for one fault (orchestrator/results/assemble.py `Credit`), as ``credit``
    sees it; each method returns summary events."""

    def drops(self) -> dict[str, Any]: ...
    def agent_started(self, robot: str, from_round: int) -> list[dict[str, Any]]: ...
    def network(self) -> dict[str, Any]: ...


# -- the registry -------------------------------------------------------------------------
class FaultSpec:
    """What every fault kind declares (see the module docstring); subclasses are frozen
    dataclasses registered with `register`."""

    kind: ClassVar[str]
    usage: ClassVar[str]  # the flag's value, as --help shows it
    help: ClassVar[str]  # what the fault does, one line for --help
    example: ClassVar[str]  # a flag value that fits a ring of 4 robots, T = 4 (the tests')
    api: ClassVar[str] = ""  # the Team method (default: kind with "_" for "-")
    api_aliases: ClassVar[dict[str, str]] = {}  # extra API keyword -> field
    hook_events: ClassVar[tuple[str, ...]] = ()  # the agent's "fault" log records it owns

    def describe(self) -> str:
        raise NotImplementedError

    @classmethod
    def validate(cls, kw: dict[str, Any]) -> None:
        """Checks across keys (``kw`` by field name); raise FaultError."""

    @classmethod
    def api_defaults(cls, kw: dict[str, Any]) -> dict[str, Any]:
        """The API's defaults for keys a call left out (by field name)."""
        return kw

    def check(self, sched: FaultSchedule) -> None:
        """Raise FaultError when the fault does not fit the team (robots, links, rounds)."""

    def apply(self, sched: FaultSchedule, k: int) -> str:
        """Turn fault ``k`` into hooks, signals or network actions; the plan's line."""
        raise NotImplementedError

    def credit(self, acc: Credit) -> list[dict[str, Any]]:
        """The fault's effect, from the run's record: summary events beyond the signals and
        agent hook records every fault gets."""
        return []

    def doomed(self) -> set[str]:
        """Robots the fault takes out of the team for good."""
        return set()

    def stall_ms(self) -> float:
        """Time the fault adds to the run (the run's deadline grows by it)."""
        return 0.0

    def round_delay_ms(self) -> float:
        """Time the fault adds to a round."""
        return 0.0

    def cut_at_end(self, topology: Topology) -> set[frozenset[str]]:
        """Links the fault still cuts when the run ends (the robots are scored by group)."""
        return set()


KINDS: dict[str, type[FaultSpec]] = {}
_S = TypeVar("_S", bound=type[FaultSpec])


def register(cls: _S) -> _S:
    """Add a fault kind (a frozen dataclass subclass of FaultSpec) to the vocabulary: its
    flag, scenario entries, plan, summary and Team method follow from the class."""
    kind = cls.kind
    if kind in KINDS:
        raise ValueError(f"fault kind {kind!r} is registered twice")
    if not re.fullmatch(r"[a-z][a-z0-9-]*", kind):
        raise ValueError(f"fault kind {kind!r}: lower-case letters, digits and '-'")
    for attr in ("usage", "help", "example"):
        if not isinstance(getattr(cls, attr, None), str):
            raise ValueError(f"fault kind {kind!r}: no {attr}")
    for f in fields(cls):  # type: ignore[arg-type]
        if "convert" not in f.metadata:
            raise ValueError(f"fault kind {kind!r}: field {f.name!r} is not declared by key()")
    if not cls.api:
        cls.api = kind.replace("-", "_")
    KINDS[kind] = cls
    return cls


def unregister(kind: str) -> None:
    """Remove a kind (tests that register a toy kind)."""
    KINDS.pop(kind, None)


def spec_keys(cls: type[FaultSpec]) -> dict[str, Field[Any]]:
    """A kind's keys (flag, file) -> its dataclass fields, in declaration order."""
    return {_key_name(f): f for f in fields(cls)}  # type: ignore[arg-type]


def by_api(name: str) -> type[FaultSpec] | None:
    """The kind whose Team method is ``name``."""
    return next((c for c in KINDS.values() if c.api == name), None)


# -- the kinds ----------------------------------------------------------------------------
def _span(f: Any) -> str:
    end = "the end" if f.until_round is None else f"round {f.until_round - 1}"
    return f"from round {f.from_round or 0} to {end}"


def _exactly_one(kind: str, kw: dict[str, Any], a: str, b: str, say: str) -> None:
    if (a in kw) == (b in kw):
        raise FaultError(f"{kind}: give exactly one of {say}")


_ROBOT = "the robot's id"
_FROM = "the first round affected (default 0)"
_UNTIL = "the first round no longer affected (default: to the end)"


class _SignalFault(FaultSpec):
    """A signal to one robot at the start of a round or at a time (kill, stall): exactly one
    of ``round`` and ``time``, a robot of the team, a round within the run."""

    robot: str
    round: int | None

    @classmethod
    def validate(cls, kw: dict[str, Any]) -> None:
        _exactly_one(cls.kind, kw, "round", "time", "round=R or time=SECONDS")

    def check(self, sched: FaultSchedule) -> None:
        sched.check_robot(self.robot, self.kind)
        sched.check_round(self.round, self.kind)


@register
@dataclass(frozen=True)
class Kill(_SignalFault):
    """SIGKILL robot at the start of ``round`` or ``time`` seconds after the start signal."""

    kind: ClassVar[str] = "kill"
    example: ClassVar[str] = "robot=1,round=2"
    usage: ClassVar[str] = "robot=ID,round=R | robot=ID,time=SECONDS"
    help: ClassVar[str] = "SIGKILL the robot"
    api_aliases: ClassVar[dict[str, str]] = {"at_round": "round", "at_time": "time"}
    hook_events: ClassVar[tuple[str, ...]] = ("exit",)
    robot: str = key(robot_id, _ROBOT)
    round: int | None = key(round_number, "the round at whose start it dies", None)
    time: float | None = key(seconds, "seconds after the start signal", None)

    def describe(self) -> str:
        when = f"at round {self.round}" if self.round is not None else f"at t = {self.time} s"
        return f"kill robot {self.robot} {when} (SIGKILL)"

    def apply(self, sched: FaultSchedule, k: int) -> str:
        if self.round is not None:
            if sched.hooks[self.robot].exit_at_round is not None:
                raise FaultError(f"kill: robot {self.robot!r} is killed at two rounds")
            sched.hook(self.robot, exit_at_round=self.round)
            return f"agent {self.robot} --exit-at-round {self.round}"
        sched.signal(k, self.robot, "SIGKILL", time=self.time)
        return f"orchestrator SIGKILLs {self.robot} at t = {self.time} s"

    def doomed(self) -> set[str]:
        return {self.robot}


@register
@dataclass(frozen=True)
class Stall(_SignalFault):
    """Freeze robot (SIGSTOP) at ``round`` or ``time`` for ``ms``, then SIGCONT."""

    kind: ClassVar[str] = "stall"
    example: ClassVar[str] = "robot=1,round=1,ms=200"
    usage: ClassVar[str] = "robot=ID,ms=D,round=R | ...,time=SECONDS"
    help: ClassVar[str] = "SIGSTOP, then SIGCONT after D ms"
    api_aliases: ClassVar[dict[str, str]] = {"at_round": "round", "at_time": "time"}
    hook_events: ClassVar[tuple[str, ...]] = ("stop", "resume")
    robot: str = key(robot_id, _ROBOT)
    ms: float = key(hold_ms, "how long it stays frozen, ms")
    round: int | None = key(round_number, "the round at whose start it freezes", None)
    time: float | None = key(seconds, "seconds after the start signal", None)

    def describe(self) -> str:
        when = f"at round {self.round}" if self.round is not None else f"at t = {self.time} s"
        return f"stall robot {self.robot} {when} for {self.ms:g} ms (SIGSTOP, then SIGCONT)"

    def apply(self, sched: FaultSchedule, k: int) -> str:
        if any(a.robot == self.robot and a.signal == "SIGSTOP" for a in sched.actions):
            # one SIGCONT would end both: overlapping stalls cannot be composed by signals
            raise FaultError(f"stall: robot {self.robot!r} has two stalls (one per robot)")
        if self.round is not None:
            sched.hook(self.robot, stop_at_round=self.round)
            sched.signal(k, self.robot, "SIGSTOP", resume_ms=self.ms)
            return (
                f"agent {self.robot} --stop-at-round {self.round}; orchestrator SIGCONTs it "
                f"{self.ms:g} ms after it stops"
            )
        sched.signal(k, self.robot, "SIGSTOP", time=self.time, resume_ms=self.ms)
        return (
            f"orchestrator SIGSTOPs {self.robot} at t = {self.time} s, SIGCONT {self.ms:g} ms later"
        )

    def stall_ms(self) -> float:
        return self.ms


@register
@dataclass(frozen=True)
class Delay(FaultSpec):
    """Delay robot's outgoing states by ``ms`` (+- ``jitter`` ms) in rounds [from, until)."""

    kind: ClassVar[str] = "delay"
    example: ClassVar[str] = "robot=1,ms=20,jitter=5,from=1,until=3"
    usage: ClassVar[str] = "robot=ID,ms=D[,jitter=J][,from=R][,until=R]"
    help: ClassVar[str] = "hold its outgoing states D ms"
    robot: str = key(robot_id, _ROBOT)
    ms: float = key(hold_ms, "how long each outgoing state is held, ms")
    jitter: float = key(jitter_ms, "plus or minus this many ms, uniform (default 0)", 0.0)
    from_round: int = key(round_number, _FROM, 0, name="from")
    until_round: int | None = key(round_number, _UNTIL, None, name="until")

    def describe(self) -> str:
        jit = f" +- {self.jitter:g}" if self.jitter else ""
        return f"delay robot {self.robot}'s outgoing states by {self.ms:g}{jit} ms {_span(self)}"

    def check(self, sched: FaultSchedule) -> None:
        sched.check_robot(self.robot, self.kind)
        sched.check_round(self.from_round, self.kind)

    def apply(self, sched: FaultSchedule, k: int) -> str:
        if sched.hooks[self.robot].delay_ms is not None:
            raise FaultError(f"delay: robot {self.robot!r} is delayed twice (one hook each)")
        rule = DelayRule(self.ms, self.from_round, sched.until(self.until_round))
        sched.hook(self.robot, delay_ms=rule, delay_jitter_ms=self.jitter)
        jitter = f" --delay-jitter-ms {self.jitter:g}" if self.jitter else ""
        return f"agent {self.robot} --delay-ms {rule.to_text()}{jitter}"

    def credit(self, acc: Credit) -> list[dict[str, Any]]:
        return acc.agent_started(self.robot, self.from_round)

    def round_delay_ms(self) -> float:
        return self.ms


@register
@dataclass(frozen=True)
class Drop(FaultSpec):
    """Drop states with probability ``p``: a robot's inputs (or every robot's) or one link."""

    kind: ClassVar[str] = "drop"
    example: ClassVar[str] = "robot=*,p=20%"
    usage: ClassVar[str] = "robot=ID|*,p=P[,from=R][,until=R] | link=A:B,p=P"
    help: ClassVar[str] = "drop states with probability P"
    p: float = key(probability, "the probability of dropping each state")
    robot: str | None = key(robot_or_every, "the receiving robot, or * (every robot)", None)
    link: tuple[str, str] | None = key(link_pair, "a link, A:B (both directions)", None)
    from_round: int = key(round_number, _FROM, 0, name="from")
    until_round: int | None = key(round_number, _UNTIL, None, name="until")

    def describe(self) -> str:
        if self.link is not None:
            what = f"states on link {self.link[0]}-{self.link[1]} (both ways)"
        elif self.robot == EVERY:
            what = "every robot's incoming states"
        else:
            what = f"robot {self.robot}'s incoming states"
        return f"drop {what} with p = {self.p:g} {_span(self)}"

    @classmethod
    def validate(cls, kw: dict[str, Any]) -> None:
        _exactly_one(cls.kind, kw, "robot", "link", "robot=ID (or robot=*) or link=A:B")

    @classmethod
    def api_defaults(cls, kw: dict[str, Any]) -> dict[str, Any]:
        if "robot" not in kw and "link" not in kw:
            return {**kw, "robot": EVERY}
        return kw

    def check(self, sched: FaultSchedule) -> None:
        sched.check_round(self.from_round, self.kind)
        if self.link is not None:
            sched.check_link(self.link, self.kind)
        elif self.robot != EVERY:
            assert self.robot is not None
            sched.check_robot(self.robot, self.kind)

    def apply(self, sched: FaultSchedule, k: int) -> str:
        pairs: list[tuple[str, str]]
        if self.link is not None:
            a, b = self.link
            pairs = [(a, b), (b, a)]
        else:
            receivers = sched.topology.ids if self.robot == EVERY else (str(self.robot),)
            pairs = [(r, s) for r in receivers for s in sched.topology.neighbors(r)]
        for receiver, sender in pairs:
            sched.drop(k, receiver, sender, self.p, self.from_round, self.until_round)
        return f"--drop on {count(len(pairs), 'receiving end')}"

    def credit(self, acc: Credit) -> list[dict[str, Any]]:
        return [acc.drops()]


PARTITION_BY = ("agents", "network")


@register
@dataclass(frozen=True)
class Partition(FaultSpec):
    """Cut the team into ``groups``: states across the cut dropped with p = 1 (by the
    agents), or the links across the cut taken down (``by="network"``, --netns)."""

    kind: ClassVar[str] = "partition"
    example: ClassVar[str] = "groups=0:1/2:3,from=2"
    usage: ClassVar[str] = "groups=A:B:C/D:E[,from=R][,until=R][,by=network]"
    help: ClassVar[str] = (
        "drop everything across the cut (by=network, --netns: take the links across it down)"
    )
    groups: tuple[tuple[str, ...], ...] = key(groups_of_ids, "the groups, 0:1:2/3:4:5")
    from_round: int = key(round_number, _FROM, 0, name="from")
    until_round: int | None = key(round_number, _UNTIL, None, name="until")
    by: str = key(one_of(*PARTITION_BY), "agents (drops, default) or network (--netns)", "agents")

    def describe(self) -> str:
        gs = " | ".join(",".join(g) for g in self.groups)
        how = " (links taken down)" if self.by == "network" else ""
        return f"partition the team into {gs}{how} {_span(self)}"

    def check(self, sched: FaultSchedule) -> None:
        sched.check_round(self.from_round, self.kind)
        seen: set[str] = set()
        for g in self.groups:
            for rid in g:
                sched.check_robot(rid, self.kind)
                if rid in seen:
                    raise FaultError(f"partition: robot {rid!r} is in two groups")
                seen.add(rid)

    def apply(self, sched: FaultSchedule, k: int) -> str:
        groups = [set(g) for g in self.groups]
        rest = set(sched.topology.ids) - set().union(*groups)
        if rest:
            groups.append(rest)
        if len(groups) < 2:
            raise FaultError("partition: needs at least two groups")
        side = {rid: i for i, g in enumerate(groups) for rid in g}
        cut = [(a, b) for a, b in sched.topology.links if side[a] != side[b]]
        if self.by == "network":
            sched.net_action(k, "down", tuple(cut), self.from_round, self.until_round)
            return f"ip link set down on both ends of {count(len(cut), 'link')} across the cut"
        for a, b in cut:
            sched.drop(k, a, b, 1.0, self.from_round, self.until_round)
            sched.drop(k, b, a, 1.0, self.from_round, self.until_round)
        return f"--drop p=1 on both ends of {count(len(cut), 'link')} across the cut"

    def credit(self, acc: Credit) -> list[dict[str, Any]]:
        return [acc.network()] if self.by == "network" else [acc.drops()]

    def cut_at_end(self, topology: Topology) -> set[frozenset[str]]:
        if self.until_round is not None:
            return set()
        side = {r: k for k, g in enumerate(self.groups) for r in g}  # the rest: one more
        return {frozenset(x) for x in topology.links if side.get(x[0], -1) != side.get(x[1], -1)}


_LINK = "a link, A:B, or * (every link)"
_SPAN = "[,from=R,until=R | from_s=S,until_s=S]"


@dataclass(frozen=True)
class _LinkFault(FaultSpec):
    """What every fault of the network itself has: a link ("*": every link) and a span in
    rounds (``from_round``/``until_round``) or in seconds after the start signal."""

    link: tuple[str, str] | str = key(link_or_every, _LINK)
    from_round: int | None = key(round_number, "the first round (needs --period-ms)", None, "from")
    until_round: int | None = key(round_number, "the first round no longer", None, "until")
    from_s: float | None = key(seconds, "on at this many s after the start signal", None)
    until_s: float | None = key(seconds, "off at this many s after the start signal", None)

    def _where(self) -> str:
        return "every link" if self.link == EVERY else f"link {self.link[0]}-{self.link[1]}"

    def span(self) -> str:
        if self.from_round is not None or self.until_round is not None:
            return _span(self)
        if self.from_s is None and self.until_s is None:
            return "for the whole run"
        end = "the end" if self.until_s is None else f"t = {self.until_s:g} s"
        return f"from t = {self.from_s or 0:g} s to {end}"

    @classmethod
    def validate(cls, kw: dict[str, Any]) -> None:
        rounds = "from_round" in kw or "until_round" in kw
        if rounds and ("from_s" in kw or "until_s" in kw):
            raise FaultError(f"{cls.kind}: give rounds (from, until) or times (from_s, until_s)")
        t0, t1 = kw.get("from_s") or 0.0, kw.get("until_s")
        if t1 is not None and t1 <= t0:
            raise FaultError(f"{cls.kind}: until_s={t1:g} must be after from_s={t0:g}")

    def check(self, sched: FaultSchedule) -> None:
        sched.check_round(self.from_round, self.kind)
        if self.link != EVERY:
            assert isinstance(self.link, tuple)
            sched.check_link(self.link, self.kind)

    def _act(self, sched: FaultSchedule, k: int, what: str, **values: Any) -> str:
        links = sched.links(self.link)
        sched.net_action(
            k, what, links, self.from_round, self.until_round, self.from_s, self.until_s, **values
        )
        return count(len(links), "link")

    def credit(self, acc: Credit) -> list[dict[str, Any]]:
        return [acc.network()]


@register
@dataclass(frozen=True)
class LinkDown(_LinkFault):
    """Take a link down (both veth ends: ``ip link set down``), then back up."""

    kind: ClassVar[str] = "link-down"
    example: ClassVar[str] = "link=0:1,from_s=0.1,until_s=0.5"
    usage: ClassVar[str] = "link=A:B|*" + _SPAN
    help: ClassVar[str] = "take the link down (--netns; rounds need --period-ms)"

    def describe(self) -> str:
        return f"take {self._where()} down {self.span()}"

    def cut_at_end(self, topology: Topology) -> set[frozenset[str]]:
        if self.until_round is not None or self.until_s is not None:
            return set()
        return {frozenset(x) for x in topology.links if self.link in (EVERY, x, x[::-1])}

    def apply(self, sched: FaultSchedule, k: int) -> str:
        where = self._act(sched, k, "down")
        return f"ip link set down on both ends of {where}, up again after"


@register
@dataclass(frozen=True)
class LinkRate(_LinkFault):
    """Limit a link's rate, both directions (a tbf qdisc: ``rate`` in tc's units)."""

    kind: ClassVar[str] = "link-rate"
    example: ClassVar[str] = "link=*,rate=1mbit"
    usage: ClassVar[str] = "link=A:B|*,rate=1mbit[,span]"
    help: ClassVar[str] = "limit the link's rate (a tbf qdisc; --netns)"
    rate: str = key(tc_rate, "the rate, in tc's units (1mbit, 500kbit, 2mbps)", "", required=True)

    def describe(self) -> str:
        return f"limit {self._where()} to {self.rate} {self.span()}"

    def apply(self, sched: FaultSchedule, k: int) -> str:
        shaped = {link for a in sched.net if a.what == "rate" for link in a.links}
        if shaped & set(sched.links(self.link)):  # one qdisc per link: spans would not compose
            raise FaultError("link-rate: a link has two link-rate faults (one per link)")
        where = self._act(sched, k, "rate", rate=self.rate)
        return f"tbf qdisc (rate {self.rate}) on both ends of {where}, removed after"


@register
@dataclass(frozen=True)
class LinkDelay(_LinkFault):
    """Hold every packet on a link ``ms`` (+- ``jitter``) ms, both directions (the relay)."""

    kind: ClassVar[str] = "link-delay"
    example: ClassVar[str] = "link=0:1,ms=20,jitter=5,from=1,until=3"
    usage: ClassVar[str] = "link=A:B|*,ms=D[,jitter=J][,span]"
    help: ClassVar[str] = "hold its packets D ms (the relay; --netns)"
    ms: float = key(hold_ms, "how long each packet is held, ms", 0.0, required=True)
    jitter: float = key(jitter_ms, "plus or minus this many ms (default 0)", 0.0)

    def describe(self) -> str:
        jit = f" +- {self.jitter:g}" if self.jitter else ""
        return f"delay packets on {self._where()} by {self.ms:g}{jit} ms {self.span()}"

    def apply(self, sched: FaultSchedule, k: int) -> str:
        where = self._act(sched, k, "impair", delay_ms=self.ms, jitter_ms=self.jitter)
        return f"the relay holds packets {self.ms:g} ms on {where} (tap devices)"


@register
@dataclass(frozen=True)
class LinkLoss(_LinkFault):
    """Lose each IP packet on a link with probability ``p``, both directions (the relay)."""

    kind: ClassVar[str] = "link-loss"
    example: ClassVar[str] = "link=*,p=0.05"
    usage: ClassVar[str] = "link=A:B|*,p=P[,span]"
    help: ClassVar[str] = "lose each of its IP packets with probability P (the relay; --netns)"
    p: float = key(probability, "the probability of losing each packet", 0.0, required=True)

    def describe(self) -> str:
        return f"lose packets on {self._where()} with p = {self.p:g} {self.span()}"

    def apply(self, sched: FaultSchedule, k: int) -> str:
        where = self._act(sched, k, "impair", loss=self.p)
        return f"the relay loses IP packets with p = {self.p:g} on {where} (tap devices)"


#: any fault (a registered kind's instance)
Fault = FaultSpec
LinkFault = _LinkFault
LINK_KINDS = (LinkDown, LinkRate, LinkDelay, LinkLoss)


# -- one fault from its keys ----------------------------------------------------------------
def make_fault(kind: str, items: Mapping[str, Any]) -> Fault:
    """Build one fault from its kind and key/value pairs (strings or JSON values)."""
    cls = KINDS.get(kind)
    if cls is None:
        raise FaultError(f"unknown fault kind {kind!r}; known: {', '.join(KINDS)}")
    specs = spec_keys(cls)
    kw: dict[str, Any] = {}
    for name, value in items.items():
        f = specs.get(name)
        if f is None:
            raise FaultError(f"{kind}: unknown key {name!r}; allowed: {', '.join(sorted(specs))}")
        kw[f.name] = f.metadata["convert"](value, name)
    missing = [n for n, f in specs.items() if f.metadata["required"] and f.name not in kw]
    if missing:
        raise FaultError(f"{kind}: missing {', '.join(sorted(missing))}")
    cls.validate(kw)
    start, until = kw.get("from_round") or 0, kw.get("until_round")
    if until is not None and until <= start:
        raise FaultError(f"{kind}: until={until} must be after from={start}")
    return cls(**kw)


def parse_flag(kind: str, spec: str) -> Fault:
    """Parse one CLI flag value, ``key=value,key=value``."""
    items: dict[str, str] = {}
    for part in spec.split(","):
        if not part.strip():
            continue
        name, sep, value = part.partition("=")
        if not sep:
            raise FaultError(f"--{kind} {spec!r}: expected key=value pairs, got {part!r}")
        if name.strip() in items:
            raise FaultError(f"--{kind} {spec!r}: {name.strip()!r} given twice")
        items[name.strip()] = value.strip()
    try:
        return make_fault(kind, items)
    except FaultError as exc:
        raise FaultError(f"--{kind} {spec!r}: {exc}") from None


def fault_to_dict(fault: Fault) -> dict[str, Any]:
    """The scenario-file form of a fault (round-trips through `make_fault`): its kind and
    every key that is required or differs from its default."""
    out: dict[str, Any] = {"kind": fault.kind}
    for name, f in spec_keys(type(fault)).items():
        value = getattr(fault, f.name)
        if value is None or (not f.metadata["required"] and value == f.default):
            continue
        if isinstance(value, tuple):
            value = [list(v) if isinstance(v, tuple) else v for v in value]
        out[name] = value
    return out


def from_api(kind: str, args: Sequence[Any], kwargs: Mapping[str, Any]) -> Fault:
    """A fault from a `Team` method's arguments: positional in field order, keywords by
    field name (``from_round``), key (``from``) or the kind's API alias (``at_round``)."""
    cls = KINDS.get(kind)
    if cls is None:
        raise FaultError(f"unknown fault kind {kind!r}; known: {', '.join(KINDS)}")
    flds = list(fields(cls))  # type: ignore[arg-type]
    if len(args) > len(flds):
        raise TypeError(f"{cls.api}() takes at most {len(flds)} positional arguments")
    kw: dict[str, Any] = {f.name: v for f, v in zip(flds, args, strict=False)}
    by_name = {f.name: f.name for f in flds} | {_key_name(f): f.name for f in flds}
    for name, value in kwargs.items():
        field_name = by_name.get(name) or cls.api_aliases.get(name)
        if field_name is None:
            allowed = sorted({f.name for f in flds} | set(cls.api_aliases))
            raise TypeError(f"{cls.api}() got an unexpected keyword {name!r}; {allowed}")
        if field_name in kw:
            raise TypeError(f"{cls.api}() got {field_name!r} twice")
        kw[field_name] = value
    kw = cls.api_defaults({n: v for n, v in kw.items() if v is not None})
    names = {f.name: _key_name(f) for f in flds}
    return make_fault(kind, {names[n]: v for n, v in kw.items()})


def api_doc(cls: type[FaultSpec]) -> str:
    """The docstring of a kind's `Team` method: what it does and each keyword."""
    lines = [(cls.__doc__ or cls.help).strip(), "", f"Keys ({cls.usage}):"]
    for f in fields(cls):  # type: ignore[arg-type]
        alias = [a for a, n in cls.api_aliases.items() if n == f.name]
        name = f.name + (f" (or {alias[0]})" if alias else "")
        lines.append(f"    {name}: {f.metadata['help']}")
    return "\n".join(lines)


# -- scenario files -------------------------------------------------------------------------
@dataclass(frozen=True)
class Scenario:
    """A scenario file: faults and, optionally, the round period."""

    faults: tuple[Fault, ...] = ()
    period_ms: float | None = None
    name: str = ""


_SCENARIO_KEYS = {"name", "faults", "period_ms"}


def load_scenario(path: str | Path) -> Scenario:
    """Read a JSON scenario file ``{"faults": [{"kind": ..., ...}], "period_ms": ...}``."""
    src = str(path)
    try:
        data = read_json_file(path, max_bytes=1 << 20)  # agent/files.py: regular, bounded
    except OSError as exc:
        raise FaultError(f"{src}: cannot read scenario file ({exc.strerror or exc})") from None
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FaultError(f"{src}: malformed JSON ({exc})") from None
    if not isinstance(data, dict):
        raise FaultError(f"{src}: expected a JSON object with 'faults'")
    unknown = sorted(set(data) - _SCENARIO_KEYS)
    if unknown:
        raise FaultError(f"{src}: unknown key(s) {unknown}; allowed: {sorted(_SCENARIO_KEYS)}")
    raw = data.get("faults", [])
    if not isinstance(raw, list):
        raise FaultError(f"{src}: 'faults' must be a list")
    faults = []
    for k, entry in enumerate(raw):
        if not isinstance(entry, dict) or "kind" not in entry:
            raise FaultError(f"{src}: fault {k} must be an object with a 'kind'")
        items = {name: v for name, v in entry.items() if name != "kind"}
        try:
            faults.append(make_fault(str(entry["kind"]), items))
        except FaultError as exc:
            raise FaultError(f"{src}: fault {k}: {exc}") from None
    period = data.get("period_ms")
    if period is not None:
        if isinstance(period, bool) or not isinstance(period, (int, float)) or period < 0:
            raise FaultError(f"{src}: period_ms must be a number >= 0")
        period = float(period)
    return Scenario(tuple(faults), period, str(data.get("name", Path(path).stem)))


# -- the CLI ---------------------------------------------------------------------------------
def _dest(kind: str) -> str:
    return "fault_" + kind.replace("-", "_")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The fault flags of ``orchestrator run``: ``--scenario`` and one per kind."""
    group = parser.add_argument_group(
        "faults (one vocabulary with the scenario file, orchestrator/faults.py)"
    )
    group.add_argument("--scenario", type=Path, help='JSON scenario file: {"faults": [...]}')
    for kind, cls in KINDS.items():
        group.add_argument(
            f"--{kind}",
            dest=_dest(kind),
            action="append",
            default=[],
            metavar="K=V,...",
            help=f"{cls.usage}: {cls.help}",
        )


def from_args(args: argparse.Namespace) -> tuple[list[Fault], float | None]:
    """The faults of parsed flags (the scenario's first, then the flags, kind by kind) and
    the scenario's period (None: it sets none). Raises FaultError."""
    faults: list[Fault] = []
    period = None
    if getattr(args, "scenario", None) is not None:
        sc = load_scenario(args.scenario)
        faults.extend(sc.faults)
        period = sc.period_ms
    for kind in KINDS:
        faults.extend(parse_flag(kind, spec) for spec in getattr(args, _dest(kind), None) or [])
    return faults, period
