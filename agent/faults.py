"""Fault hooks a robot can be started with: small frozen data, applied by agent/runtime.py.

``--exit-at-round R`` and ``--stop-at-round R`` act at the start of round R (after the log
record is flushed); ``--delay-ms D[:R0[:R1]]`` holds each outgoing state of rounds R0..R1
for D ms, plus or minus ``--delay-jitter-ms J`` (uniform; never below 0);
``--drop FROM:P[:R0[:R1]]`` drops incoming states from neighbour FROM with probability P in
rounds R0..R1. Round ranges are inclusive; R1 omitted means to the end.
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
    """Drop incoming states from ``sender`` with probability ``p`` in rounds first..last."""

    sender: str
    p: float
    first: int = 0
    last: int | None = None

    def to_text(self) -> str:
        """The rule as the agent's ``--drop`` flag takes it (parse_drop reads it back)."""
        tail = "" if self.last is None else f":{self.last}"
        return f"{self.sender}:{self.p!r}:{self.first}{tail}"

    def applies(self, sender: str, round_: int) -> bool:
        """Whether this rule covers a state of ``sender`` for ``round_``."""
        in_range = self.first <= round_ and (self.last is None or round_ <= self.last)
        return sender == self.sender and in_range


def parse_drop(text: str) -> DropRule:
    """Parse ``FROM:P[:R0[:R1]]`` (R1 inclusive; open-ended when omitted)."""
    parts = text.split(":")
    if not 2 <= len(parts) <= 4:
        raise FaultError(f"{text!r}: expected FROM:P[:R0[:R1]]")
    try:
        sender = keys.check_id(parts[0])
        p = float(parts[1])
        first, last = _rounds(parts[2:])
    except ValueError as exc:
        raise FaultError(f"{text!r}: {exc}") from None
    if not 0.0 <= p <= 1.0:
        raise FaultError(f"{text!r}: need 0 <= P <= 1")
    return DropRule(sender, p, first, last)


@dataclass(frozen=True)
class DelayRule:
    """Hold outgoing states ``ms`` milliseconds in rounds first..last."""

    ms: float
    first: int = 0
    last: int | None = None

    def to_text(self) -> str:
        """The rule as the agent's ``--delay-ms`` flag takes it (parse_delay reads it back)."""
        tail = "" if self.last is None else f":{self.last}"
        return f"{self.ms!r}:{self.first}{tail}"

    def applies(self, round_: int) -> bool:
        """Whether this rule covers my state for ``round_``."""
        return self.first <= round_ and (self.last is None or round_ <= self.last)


def _rounds(parts: Sequence[str]) -> tuple[int, int | None]:
    first = int(parts[0]) if parts else 0
    last = int(parts[1]) if len(parts) > 1 else None
    if first < 0 or (last is not None and last < first):
        raise ValueError("need 0 <= R0 <= R1")
    return first, last


def parse_delay(text: str) -> DelayRule:
    """Parse ``D[:R0[:R1]]`` (milliseconds, rounds inclusive; open-ended when R1 is omitted)."""
    parts = text.split(":")
    if not 1 <= len(parts) <= 3:
        raise FaultError(f"{text!r}: expected D[:R0[:R1]]")
    try:
        ms = float(parts[0])
        first, last = _rounds(parts[1:])
    except ValueError as exc:
        raise FaultError(f"{text!r}: {exc}") from None
    if not math.isfinite(ms) or ms < 0:
        raise FaultError(f"{text!r}: the delay must be >= 0 ms")
    return DelayRule(ms, first, last)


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
) -> Callable[[str, int], bool] | None:
    """A coin per incoming state covered by a rule, drawn from (seed, receiver, sender,
    round) (agent/inputs.py), not from arrival order; None when there are no rules."""
    if not rules:
        return None

    def drop(sender: str, round_: int) -> bool:
        u = uniform("l2gnn-drop", seed, receiver, sender, round_)
        return any(r.applies(sender, round_) and u < r.p for r in rules)

    return drop


def kill_self() -> None:
    """Die abruptly, as a crashed robot would (no cleanup, no final record)."""
    os.kill(os.getpid(), signal.SIGKILL)


def stop_self() -> None:
    """Freeze until someone sends SIGCONT, as a stalled robot would."""
    os.kill(os.getpid(), signal.SIGSTOP)
