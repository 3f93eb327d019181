"""A moving team's links per round, as a file: the world writes it, each robot reads its own.

The orchestrator computes the team's timeline (agent/world.py `timeline`: round r at
t = r x period, the unit disk of the positions then) and writes it once, before any robot
starts; every robot reads it with ``--links FILE`` and knows, without a message, which
neighbours round r links it to. The file is JSON::

    {"format": "gnn-lambda2-links", "version": 1, "period_ms": float,
     "robots": [id, ...], "rounds": [[[a, b], ...], ...]}

``robots`` is the whole team (the access control admits exactly these: agent/security.py),
``rounds[r]`` the links of round r (pairs of robots of the team, each once, no self-loop).
A round past the last one keeps the last round's links. `write` is the one writer, `load`
the one reader; a bad file is a one-line `ScheduleError` naming it.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

FORMAT, VERSION = "gnn-lambda2-links", 1


class ScheduleError(ValueError):
    """A links file that cannot be used; the message is one line naming the file."""


@dataclass(frozen=True)
class LinkSchedule:
    """Robot ``me``'s neighbours in every round of a moving team (module docstring)."""

    me: str
    robots: tuple[str, ...]
    rounds: tuple[frozenset[str], ...]  # my neighbours in round r
    period_ms: float = 0.0

    def at(self, t: int) -> frozenset[str]:
        """My neighbours in round ``t`` (the last round's past the end; round 0's before)."""
        return self.rounds[min(max(t, 0), len(self.rounds) - 1)]

    @property
    def union(self) -> frozenset[str]:
        """Every robot I am linked to in some round: the ones I dial and wait for at start."""
        return frozenset().union(*self.rounds)

    @property
    def team(self) -> frozenset[str]:
        """The team but me: the robots the access control admits."""
        return frozenset(self.robots) - {self.me}

    @classmethod
    def of_links(
        cls, me: str, robots: Sequence[str], rounds: Sequence[Sequence[tuple[str, str]]],
        period_ms: float = 0.0,
    ) -> LinkSchedule:  # fmt: skip
        """From the team's links of every round (agent/world.py `Timeline.links`)."""
        mine = tuple(
            frozenset(b if a == me else a for a, b in links if me in (a, b)) for links in rounds
        )
        return cls(me, tuple(robots), mine, float(period_ms))


def write(
    path: str | Path, robots: Sequence[str], rounds: Sequence[Sequence[tuple[str, str]]],
    period_ms: float,
) -> Path:  # fmt: skip
    """Write the team's links file (module docstring)."""
    body = {
        "format": FORMAT,
        "version": VERSION,
        "period_ms": float(period_ms),
        "robots": list(robots),
        "rounds": [[[a, b] for a, b in links] for links in rounds],
    }
    path = Path(path)
    path.write_text(json.dumps(body, separators=(",", ":")) + "\n", encoding="utf-8")
    return path


def load(path: str | Path, me: str) -> LinkSchedule:
    """Robot ``me``'s schedule from the links file at ``path``; ScheduleError if it is bad."""
    try:
        body = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise ScheduleError(f"links file {path}: {exc}") from None
    try:
        return _parse(body, me)
    except (TypeError, ValueError, KeyError) as exc:
        raise ScheduleError(f"links file {path}: {exc}") from None


def _parse(body: object, me: str) -> LinkSchedule:
    if not isinstance(body, dict) or body.get("format") != FORMAT:
        raise ValueError(f"not a {FORMAT} file")
    if body.get("version") != VERSION:
        raise ValueError(f"version {body.get('version')!r}, expected {VERSION}")
    unknown = set(body) - {"format", "version", "period_ms", "robots", "rounds"}
    if unknown:
        raise ValueError(f"unknown keys {sorted(unknown)}")
    robots = body["robots"]
    if not isinstance(robots, list) or not all(isinstance(r, str) for r in robots):
        raise ValueError("'robots' must be a list of ids")
    if len(set(robots)) != len(robots) or me not in robots:
        raise ValueError(f"'robots' must name each robot once, {me!r} included")
    rounds = body["rounds"]
    if not isinstance(rounds, list) or not rounds:
        raise ValueError("'rounds' must be a non-empty list")
    team, out = set(robots), []
    for r, links in enumerate(rounds):
        pairs = [tuple(p) for p in links]
        if any(len(p) != 2 or p[0] == p[1] or not set(p) <= team for p in pairs):
            raise ValueError(f"round {r}: a link must be two different robots of the team")
        if len({frozenset(p) for p in pairs}) != len(pairs):
            raise ValueError(f"round {r}: a link is listed twice")
        out.append([(str(a), str(b)) for a, b in pairs])
    return LinkSchedule.of_links(me, robots, out, float(body.get("period_ms", 0.0)))


def check_windows(rounds: int, config: Any) -> None:
    """A learned model on a moving team runs ``rounds`` rounds in windows of its T
    (agent/moving.py `Windowed`): a multiple of T. ValueError, one line. (A model that reads
    hop profiles restarts its ball with h at every window, from that round's neighbours.)"""
    if rounds % config.steps:
        raise ValueError(f"--rounds {rounds} must be a multiple of the model's T = {config.steps}")
