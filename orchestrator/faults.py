"""Faults as data: small frozen dataclasses, parsed from CLI flags or a scenario file.

One vocabulary for both (the keys of a scenario entry are the ``key=value`` pairs of the
flag)::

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
    --link-loss  link=3:4|*,p=P[,...]                 (orchestrator/relay.py)

A link fault lasts from round ``from`` to ``until`` (rounds need ``--period-ms``: the
orchestrator acts at known times, half a period before the round) or from ``from_s`` to
``until_s`` seconds after the start signal; with neither, the whole run.

Rounds are 0-based; ``from`` is the first affected round, ``until`` the first round no
longer affected (default: the end of the run, so every fault ends by itself). A kill is
permanent; a stall lasts ``ms``. Robots left out of ``groups`` form one more group. What
each fault does to the processes is decided in one place: orchestrator/inject.py.
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import MISSING, dataclass, fields
from pathlib import Path
from typing import Any, ClassVar

from agent.files import read_json_file
from agent.keys import is_id

EVERY = "*"


class FaultError(ValueError):
    """A fault that cannot be parsed or applied; the message is one line."""


@dataclass(frozen=True)
class Kill:
    """SIGKILL robot at the start of ``round`` or ``time`` seconds after the start signal."""

    kind: ClassVar[str] = "kill"
    robot: str
    round: int | None = None
    time: float | None = None

    def describe(self) -> str:
        when = f"at round {self.round}" if self.round is not None else f"at t = {self.time} s"
        return f"kill robot {self.robot} {when} (SIGKILL)"


@dataclass(frozen=True)
class Stall:
    """Freeze robot (SIGSTOP) at ``round`` or ``time`` for ``ms``, then SIGCONT."""

    kind: ClassVar[str] = "stall"
    robot: str
    ms: float
    round: int | None = None
    time: float | None = None

    def describe(self) -> str:
        when = f"at round {self.round}" if self.round is not None else f"at t = {self.time} s"
        return f"stall robot {self.robot} {when} for {self.ms:g} ms (SIGSTOP, then SIGCONT)"


@dataclass(frozen=True)
class Delay:
    """Delay robot's outgoing states by ``ms`` (+- ``jitter`` ms) in rounds [from, until)."""

    kind: ClassVar[str] = "delay"
    robot: str
    ms: float
    jitter: float = 0.0
    from_round: int = 0
    until_round: int | None = None

    def describe(self) -> str:
        jit = f" +- {self.jitter:g}" if self.jitter else ""
        return f"delay robot {self.robot}'s outgoing states by {self.ms:g}{jit} ms {_span(self)}"


@dataclass(frozen=True)
class Drop:
    """Drop states with probability ``p``: a robot's inputs (or every robot's) or one link."""

    kind: ClassVar[str] = "drop"
    p: float
    robot: str | None = None
    link: tuple[str, str] | None = None
    from_round: int = 0
    until_round: int | None = None

    def describe(self) -> str:
        if self.link is not None:
            what = f"states on link {self.link[0]}-{self.link[1]} (both ways)"
        elif self.robot == EVERY:
            what = "every robot's incoming states"
        else:
            what = f"robot {self.robot}'s incoming states"
        return f"drop {what} with p = {self.p:g} {_span(self)}"


PARTITION_BY = ("agents", "network")


@dataclass(frozen=True)
class Partition:
    """Cut the team into ``groups``: states across the cut dropped with p = 1 (by the
    agents), or the links across the cut taken down (``by="network"``, --netns)."""

    kind: ClassVar[str] = "partition"
    groups: tuple[tuple[str, ...], ...]
    from_round: int = 0
    until_round: int | None = None
    by: str = "agents"

    def describe(self) -> str:
        gs = " | ".join(",".join(g) for g in self.groups)
        how = " (links taken down)" if self.by == "network" else ""
        return f"partition the team into {gs}{how} {_span(self)}"


@dataclass(frozen=True)
class _LinkFault:
    """What every fault of the network itself has: a link ("*": every link) and a span in
    rounds (``from_round``/``until_round``) or in seconds after the start signal."""

    link: tuple[str, str] | str
    from_round: int | None = None
    until_round: int | None = None
    from_s: float | None = None
    until_s: float | None = None

    def _where(self) -> str:
        return "every link" if self.link == EVERY else f"link {self.link[0]}-{self.link[1]}"

    def span(self) -> str:
        if self.from_round is not None or self.until_round is not None:
            return _span(self)
        if self.from_s is None and self.until_s is None:
            return "for the whole run"
        end = "the end" if self.until_s is None else f"t = {self.until_s:g} s"
        return f"from t = {self.from_s or 0:g} s to {end}"


@dataclass(frozen=True)
class LinkDown(_LinkFault):
    """Take a link down (both veth ends: ``ip link set down``), then back up."""

    kind: ClassVar[str] = "link-down"

    def describe(self) -> str:
        return f"take {self._where()} down {self.span()}"


@dataclass(frozen=True)
class LinkRate(_LinkFault):
    """Limit a link's rate, both directions (a tbf qdisc: ``rate`` in tc's units)."""

    kind: ClassVar[str] = "link-rate"
    rate: str = ""

    def describe(self) -> str:
        return f"limit {self._where()} to {self.rate} {self.span()}"


@dataclass(frozen=True)
class LinkDelay(_LinkFault):
    """Hold every packet on a link ``ms`` (+- ``jitter``) ms, both directions (the relay)."""

    kind: ClassVar[str] = "link-delay"
    ms: float = 0.0
    jitter: float = 0.0

    def describe(self) -> str:
        jit = f" +- {self.jitter:g}" if self.jitter else ""
        return f"delay packets on {self._where()} by {self.ms:g}{jit} ms {self.span()}"


@dataclass(frozen=True)
class LinkLoss(_LinkFault):
    """Lose each IP packet on a link with probability ``p``, both directions (the relay)."""

    kind: ClassVar[str] = "link-loss"
    p: float = 0.0

    def describe(self) -> str:
        return f"lose packets on {self._where()} with p = {self.p:g} {self.span()}"


LinkFault = LinkDown | LinkRate | LinkDelay | LinkLoss
LINK_KINDS = (LinkDown, LinkRate, LinkDelay, LinkLoss)
Fault = Kill | Stall | Delay | Drop | Partition | LinkDown | LinkRate | LinkDelay | LinkLoss
KINDS: dict[str, type[Fault]] = {
    c.kind: c for c in (Kill, Stall, Delay, Drop, Partition, *LINK_KINDS)
}
# File/flag key -> dataclass field, where they differ ("from" is a Python keyword); the
# fields' names are the ones of the agent's rules (agent/faults.py), one convention end to end.
_ALIASES = {"from": "from_round", "until": "until_round"}
_FIELD_NAMES = {v: k for k, v in _ALIASES.items()}
#: a tc rate: a number and a unit (bit, kbit, mbit, gbit, bps, kbps, mbps, gbps)
RATE_PATTERN = re.compile(r"^[0-9]+(\.[0-9]+)?([kmg]?bit|[kmg]?bps)$")
#: fields a link fault need not be given (the rest are required: rate, ms, p)
_OPTIONAL_LINK = {"from_round", "until_round", "from_s", "until_s", "jitter"}


def _span(f: Delay | Drop | Partition | _LinkFault) -> str:
    end = "the end" if f.until_round is None else f"round {f.until_round - 1}"
    return f"from round {f.from_round or 0} to {end}"


def _robot(value: Any, key: str, allow_every: bool = False) -> str:
    if isinstance(value, bool) or not isinstance(value, (str, int)):
        raise FaultError(f"{key}={value!r} is not a robot id")
    rid = str(value).strip()
    if allow_every and rid == EVERY:
        return rid
    if not is_id(rid):
        raise FaultError(f"{key}={rid!r} is not a robot id")
    return rid


def _ids(value: Any, key: str) -> tuple[str, ...]:
    parts = value.split(":") if isinstance(value, str) else value
    if not isinstance(parts, (list, tuple)) or not parts:
        raise FaultError(f"{key}={value!r}: expected robot ids separated by ':'")
    return tuple(_robot(p, key) for p in parts)


def _number(value: Any, key: str, percent: bool = False) -> float:
    text = value.strip() if isinstance(value, str) else value
    scale = 1.0
    if percent and isinstance(text, str) and text.endswith("%"):
        text, scale = text[:-1], 0.01
    if isinstance(text, str) and key == "ms" and text.endswith("ms"):
        text = text[:-2]
    if isinstance(text, str) and key == "time" and text.endswith("s"):
        text = text[:-1]
    try:
        number = float(text) * scale
    except (TypeError, ValueError):
        raise FaultError(f"{key}={value!r} is not a number") from None
    if isinstance(value, bool) or not math.isfinite(number):
        raise FaultError(f"{key}={value!r} is not a number")
    return number


def _round(value: Any, key: str) -> int:
    number = _number(value, key)
    if number != int(number) or number < 0:
        raise FaultError(f"{key}={value!r} must be a round number (an integer >= 0)")
    return int(number)


def _convert(kind: str, key: str, value: Any) -> Any:
    if key == "robot":
        return _robot(value, key, allow_every=(kind == "drop"))
    if key == "link" and issubclass(KINDS[kind], _LinkFault) and value == EVERY:
        return EVERY
    if key == "rate":
        text = str(value).strip().lower()
        if not RATE_PATTERN.fullmatch(text) or float(re.sub(r"[a-z]+$", "", text)) <= 0:
            raise FaultError(f"rate={value!r}: expected a rate such as 1mbit, 500kbit, 2mbps")
        return text
    if key == "by":
        if value not in PARTITION_BY:
            raise FaultError(f"by={value!r}: expected one of {', '.join(PARTITION_BY)}")
        return value
    if key in ("from_s", "until_s"):
        number = _number(value, "time")
        if number < 0:
            raise FaultError(f"{key}={value!r} must be >= 0")
        return number
    if key == "link":
        ends = _ids(value, key)
        if len(ends) != 2:
            raise FaultError(f"link={value!r}: expected two robot ids, such as 3:4")
        return ends
    if key == "groups":
        raw = value.split("/") if isinstance(value, str) else value
        if not isinstance(raw, (list, tuple)) or not raw:
            raise FaultError(f"groups={value!r}: expected groups such as 0:1:2/3:4:5")
        return tuple(_ids(g, key) for g in raw)
    if key in ("round", "from_round", "until_round"):
        return _round(value, _FIELD_NAMES.get(key, key))
    if key == "p":
        p = _number(value, key, percent=True)
        if not 0.0 <= p <= 1.0:
            raise FaultError(f"p={value!r} must be a probability in [0, 1] (or a percentage)")
        return p
    if key in ("ms", "time", "jitter"):
        number = _number(value, "ms" if key == "jitter" else key)
        if number < 0 or (key == "ms" and number == 0):
            raise FaultError(f"{key}={value!r} must be positive")
        return number
    raise AssertionError(key)


def make_fault(kind: str, items: Mapping[str, Any]) -> Fault:
    """Build one fault from its kind and key/value pairs (strings or JSON values)."""
    cls = KINDS.get(kind)
    if cls is None:
        raise FaultError(f"unknown fault kind {kind!r}; known: {', '.join(KINDS)}")
    names = {f.name for f in fields(cls)}
    allowed = sorted(_FIELD_NAMES.get(n, n) for n in names)
    kw: dict[str, Any] = {}
    for key, value in items.items():
        name = _ALIASES.get(key, key)
        if name not in names or key in _FIELD_NAMES:
            raise FaultError(f"{kind}: unknown key {key!r}; allowed: {', '.join(allowed)}")
        kw[name] = _convert(kind, name, value)
    required = {f.name for f in fields(cls) if f.default is MISSING}
    link_fault = issubclass(cls, _LinkFault)
    if link_fault:  # their value fields have defaults only to follow `link`
        required = {f.name for f in fields(cls)} - _OPTIONAL_LINK
    missing = sorted(_FIELD_NAMES.get(n, n) for n in required - set(kw))
    if missing:
        raise FaultError(f"{kind}: missing {', '.join(missing)}")
    if kind in ("kill", "stall") and ("round" in kw) == ("time" in kw):
        raise FaultError(f"{kind}: give exactly one of round=R or time=SECONDS")
    if kind == "drop" and ("robot" in kw) == ("link" in kw):
        raise FaultError("drop: give exactly one of robot=ID (or robot=*) or link=A:B")
    start, until = kw.get("from_round") or 0, kw.get("until_round")
    if until is not None and until <= start:
        raise FaultError(f"{kind}: until={until} must be after from={start}")
    if link_fault:
        rounds = "from_round" in kw or "until_round" in kw
        if rounds and ("from_s" in kw or "until_s" in kw):
            raise FaultError(f"{kind}: give rounds (from, until) or times (from_s, until_s)")
        t0, t1 = kw.get("from_s") or 0.0, kw.get("until_s")
        if t1 is not None and t1 <= t0:
            raise FaultError(f"{kind}: until_s={t1:g} must be after from_s={t0:g}")
    return cls(**kw)


def parse_flag(kind: str, spec: str) -> Fault:
    """Parse one CLI flag value, ``key=value,key=value``."""
    items: dict[str, str] = {}
    for part in spec.split(","):
        if not part.strip():
            continue
        key, sep, value = part.partition("=")
        if not sep:
            raise FaultError(f"--{kind} {spec!r}: expected key=value pairs, got {part!r}")
        if key.strip() in items:
            raise FaultError(f"--{kind} {spec!r}: {key.strip()!r} given twice")
        items[key.strip()] = value.strip()
    try:
        return make_fault(kind, items)
    except FaultError as exc:
        raise FaultError(f"--{kind} {spec!r}: {exc}") from None


def fault_to_dict(fault: Fault) -> dict[str, Any]:
    """The scenario-file form of a fault (round-trips through `make_fault`)."""
    out: dict[str, Any] = {"kind": fault.kind}
    for f in fields(fault):
        value = getattr(fault, f.name)
        if value is None or (f.name == "jitter" and value == 0):
            continue
        if f.name == "from_round" and value == 0 and not isinstance(fault, _LinkFault):
            continue  # a link fault's from=0 says "in rounds" (without it: the whole run)
        if f.name == "by" and value == "agents":
            continue
        if isinstance(value, tuple):
            value = [list(v) if isinstance(v, tuple) else v for v in value]
        out[_FIELD_NAMES.get(f.name, f.name)] = value
    return out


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
        items = {key: v for key, v in entry.items() if key != "kind"}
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
