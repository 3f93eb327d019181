"""Fault hooks a robot can be started with: small frozen data, applied by agent/runtime.py.

``--exit-at-round R`` and ``--stop-at-round R`` act at the start of round R (after the log
record is flushed); ``--delay-ms D[:FROM[:UNTIL]]`` holds each outgoing state of rounds
FROM..UNTIL-1 for D ms, plus or minus ``--delay-jitter-ms J`` (uniform; never below 0);
``--drop SENDER:P[:FROM[:UNTIL]]`` drops incoming states from neighbour SENDER with
probability P in rounds FROM..UNTIL-1 (several ``--drop`` rules share one coin per state:
`drop_predicate`).

One round convention end to end (the orchestrator's faults, these rules, the logs): ``from``
is the first affected round, ``until`` the first round no longer affected (half-open), and
an omitted ``until`` means to the end of the run. In code the fields are ``from_round`` and
``until_round``.
"""

from __future__ import annotations

import math
import os
import signal
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from agent import keys
from agent.inputs import uniform


class FaultError(ValueError):
    """A fault specification that cannot be parsed; the message is one line."""


@dataclass(frozen=True)
class DropRule:
    """Drop incoming states from ``sender`` with probability ``p`` in rounds
    ``from_round`` .. ``until_round`` - 1 (to the end when ``until_round`` is None)."""

    sender: str
    p: float
    from_round: int = 0
    until_round: int | None = None

    def to_text(self) -> str:
        """The rule as the agent's ``--drop`` flag takes it (parse_drop reads it back)."""
        tail = "" if self.until_round is None else f":{self.until_round}"
        return f"{self.sender}:{self.p!r}:{self.from_round}{tail}"

    def applies(self, sender: str, round_: int) -> bool:
        """Whether this rule covers a state of ``sender`` for ``round_``."""
        return sender == self.sender and _covers(self.from_round, self.until_round, round_)


def _covers(from_round: int, until_round: int | None, round_: int) -> bool:
    return from_round <= round_ and (until_round is None or round_ < until_round)


def parse_drop(text: str) -> DropRule:
    """Parse ``SENDER:P[:FROM[:UNTIL]]`` (UNTIL the first round not affected; open-ended
    when omitted)."""
    parts = text.split(":")
    if not 2 <= len(parts) <= 4:
        raise FaultError(f"{text!r}: expected SENDER:P[:FROM[:UNTIL]]")
    try:
        sender = keys.check_id(parts[0])
        p = float(parts[1])
        start, until = _rounds(parts[2:])
    except ValueError as exc:
        raise FaultError(f"{text!r}: {exc}") from None
    if not 0.0 <= p <= 1.0:
        raise FaultError(f"{text!r}: need 0 <= P <= 1")
    return DropRule(sender, p, start, until)


@dataclass(frozen=True)
class DelayRule:
    """Hold outgoing states ``ms`` milliseconds in rounds ``from_round`` .. ``until_round`` - 1."""

    ms: float
    from_round: int = 0
    until_round: int | None = None

    def to_text(self) -> str:
        """The rule as the agent's ``--delay-ms`` flag takes it (parse_delay reads it back)."""
        tail = "" if self.until_round is None else f":{self.until_round}"
        return f"{self.ms!r}:{self.from_round}{tail}"

    def applies(self, round_: int) -> bool:
        """Whether this rule covers my state for ``round_``."""
        return _covers(self.from_round, self.until_round, round_)


def _rounds(parts: Sequence[str]) -> tuple[int, int | None]:
    start = int(parts[0]) if parts else 0
    until = int(parts[1]) if len(parts) > 1 else None
    if start < 0 or (until is not None and until <= start):
        raise ValueError("need 0 <= FROM < UNTIL")
    return start, until


def parse_delay(text: str) -> DelayRule:
    """Parse ``D[:FROM[:UNTIL]]`` (milliseconds; UNTIL the first round not affected,
    open-ended when omitted)."""
    parts = text.split(":")
    if not 1 <= len(parts) <= 3:
        raise FaultError(f"{text!r}: expected D[:FROM[:UNTIL]]")
    try:
        ms = float(parts[0])
        start, until = _rounds(parts[1:])
    except ValueError as exc:
        raise FaultError(f"{text!r}: {exc}") from None
    if not math.isfinite(ms) or ms < 0:
        raise FaultError(f"{text!r}: the delay must be >= 0 ms")
    return DelayRule(ms, start, until)


def delay_function(
    rule: DelayRule | None, jitter_ms: float, seed: int, robot: str
) -> Callable[[int], float]:
    """Seconds to hold my state for a round (0 outside the rule's rounds); the jitter is
    drawn from (seed, robot, round) (agent/inputs.py), so a rerun repeats it."""
    rule = rule or DelayRule(0.0)

    def delay(round_: int) -> float:
        if not rule.applies(round_):
            return 0.0
        u = uniform("l2gnn-jitter", seed, robot, round_) if jitter_ms else 0.5
        return max(0.0, rule.ms + jitter_ms * (2.0 * u - 1.0)) / 1e3

    return delay


def drop_predicate(
    rules: Sequence[DropRule], seed: int, receiver: str
) -> Callable[[str, int], tuple[int, ...]] | None:
    """Which rules drop an incoming state: one coin u per state, drawn from (seed, receiver,
    sender, round) (agent/inputs.py), not from arrival order, shared by every rule; the
    state is dropped by each rule that covers it with p > u (their indices in ``rules``,
    empty: kept). So rules that overlap drop it as the largest p alone would, and each is
    told apart in the log (``injected``). None when there are no rules."""
    if not rules:
        return None

    def drop(sender: str, round_: int) -> tuple[int, ...]:
        u = uniform("l2gnn-drop", seed, receiver, sender, round_)
        return tuple(i for i, r in enumerate(rules) if r.applies(sender, round_) and u < r.p)

    return drop


def kill_self() -> None:
    """Die abruptly, as a crashed robot would (no cleanup, no final record)."""
    os.kill(os.getpid(), signal.SIGKILL)


def stop_self() -> None:
    """Freeze until someone sends SIGCONT, as a stalled robot would."""
    os.kill(os.getpid(), signal.SIGSTOP)
