"""A robot of a moving team: its neighbours change between rounds, as its links file says.

The world (the orchestrator) writes the team's links of every round before any robot starts
(agent/schedule.py); `MovingRobot` is agent/runtime.py `Robot` with one change: at the start
of round r its neighbours are round r's (`LinkSchedule.at`). Every robot it is ever linked to
is dialled when its session opens (its ``--neighbors`` are that union, so zenoh holds every
possible link from the start: zenoh-python cannot add a link to an open session) and waited
for at the barrier; from round 0 on a gate decides which links carry states:

* the inbox drops a message from a neighbour not linked in the message's round
  (``off_link``, agent/wire.py `Inbox.gate`), so the states heard in round r are exactly
  round r's neighbours';
* round r waits only for round r's neighbours: a lost neighbour costs no round timeout;
* the algorithm learns the new set before it makes its message of the round
  (agent/flood.py `LinkState.relink`: a new record, sequence + 1, so the team's flood
  re-converges on the changed graph; the classical and learned steps use the neighbours
  heard, so they need nothing more); h(0) is made from round 0's neighbours (a GNN's degree
  input), the classical estimator's degree bound from all it will ever have (an upper bound);
* a learned model given ``--rounds N`` (a multiple of its T) runs in windows of T
  (`Windowed`): h restarts from round t's neighbours at every t % T == 0, and the round
  records carry ``window``;
* the flood never stops early (the graph may change again: it runs every round), so a
  neighbour's ``done`` token ends no wait;
* every round and agree record carries ``neighbors``, the set of that round; the final
  record's ``upper_bound`` is null (the agreement's hop levels mix several graphs).

Both ends of a link read the same file, so a link comes and goes at the same round on both.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np
import zenoh

from agent.config import AgentConfig
from agent.log import JsonLog
from agent.rounds import ModelRounds
from agent.runtime import Robot
from agent.schedule import LinkSchedule
from agent.weights import Weights


class Windowed:
    """A learned model run in windows of its T rounds (``--rounds N``, N a multiple of T):
    round t is its round t % T, and `MovingRounds` restarts h at every window's first round.
    Everything else is the model's."""

    def __init__(self, inner: Any, rounds: int) -> None:
        self.inner, self.window, self.steps = inner, int(inner.steps), int(rounds)

    def __getattr__(self, name: str) -> Any:
        return getattr(self.inner, name)

    def step(
        self, h: np.ndarray, heard: Any, absent: Any = (), gone: Any = (), t: int = 0
    ) -> np.ndarray:
        return self.inner.step(h, heard, absent, gone, t % self.window)  # type: ignore[no-any-return]

    def round_estimate(self, t: int, h: np.ndarray) -> float | None:
        return self.inner.round_estimate(t % self.window, h)  # type: ignore[no-any-return]


class MovingRounds(ModelRounds):
    """`ModelRounds` whose round-t message is made after the robot has moved to round t's
    neighbours (``relink(t)``); for a `Windowed` model, h restarts from ``start_cfg(t)``
    (my neighbours of round t) at every window's first round."""

    def __init__(
        self, algo: Any, cfg: AgentConfig, relink: Any, start_cfg: Callable[[int], AgentConfig]
    ) -> None:
        super().__init__(algo, start_cfg(0) if algo.name != "classical" else cfg)
        self._relink, self._start_cfg = relink, start_cfg
        self.window = algo.window if isinstance(algo, Windowed) else 0

    def message(self, t: int, final: bool = False) -> Any:
        self._relink(t)
        if self.window and t and t % self.window == 0:
            self.h = self.algo.start(self._start_cfg(t))
        return super().message(t, final)

    def fields(self, t: int) -> dict[str, Any]:
        out = super().fields(t)
        if self.window:
            out["window"] = t // self.window
            if "partial" in out:
                out["partial"] = t % self.window < self.window - 1
        return out


class MovingRobot(Robot):
    """A `Robot` whose neighbours in round r are ``schedule.at(r)`` (module docstring)."""

    def __init__(
        self,
        cfg: AgentConfig,
        weights: Weights | None,
        log: JsonLog,
        zconf: zenoh.Config,
        schedule: LinkSchedule,
    ) -> None:
        super().__init__(cfg, weights, log, zconf)
        self.schedule = schedule
        self.inbox.gate = schedule.at
        if self.algo.name == "flood":  # no early stop, and 0 when the team is split
            self.algo.team = frozenset(schedule.robots)
        #: nobody stops early, so a ``done`` token only says a neighbour's last round is
        #: over: its last state may still be on the way, and is waited for
        self._done_ends = False
        if self.algo.name == "gnn" and cfg.rounds is not None:  # windows of T rounds
            self.algo = Windowed(self.algo, cfg.rounds)
            self.steps = self.inbox.steps = cfg.rounds
        # h(0) from round 0's neighbours (a GNN's degree input, the flood's first record);
        # the classical estimator's degree bound starts from all of them (an upper bound)
        self.model = MovingRounds(self.algo, cfg, self._relink, self._start_cfg)
        self._linked_round: int | None = None

    def _start_cfg(self, t: int) -> AgentConfig:
        """My configuration with round t's neighbours: what h restarts from."""
        return replace(self.cfg, neighbors=tuple(sorted(self.schedule.at(t))))

    def _relink(self, t: int) -> None:
        """Round t's neighbours: the ones waited for, heard and stepped with."""
        if self._linked_round == t:
            return
        self._linked_round = t
        now = self.schedule.at(t)
        self.neighbors = self.records.neighbors = self.model.neighbors = now
        relink = getattr(self.algo, "relink", None)
        if relink is not None:  # a dead neighbour (its token gone) is not linked again
            relink(t, now, frozenset(self.inbox.dead & now))

    def _exchange(self, t: int, payload: bytes) -> tuple[dict[str, Any], float]:
        self._relink(t)  # an agreement round (a model round's message relinked already)
        return super()._exchange(t, payload)

    def _fields(self) -> dict[str, Any]:
        """The final record's fields, without the agreement's ``upper_bound``: its hop
        levels mix the graphs of several rounds, which proves nothing about any one."""
        fields = super()._fields()
        if "upper_bound" in fields:
            fields["upper_bound"] = None
        return fields

    def _round_record(self, kind: str, t: int, got: dict[str, Any], begin: float) -> dict:
        record = super()._round_record(kind, t, got, begin)
        record["neighbors"] = sorted(self.neighbors)
        return record
