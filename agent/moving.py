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
* the flood never stops early (the graph may change again: it runs every round), so a
  neighbour's ``done`` token ends no wait;
* every round and agree record carries ``neighbors``, the set of that round; the final
  record's ``upper_bound`` is null (the agreement's hop levels mix several graphs).

Both ends of a link read the same file, so a link comes and goes at the same round on both.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import zenoh

from agent.config import AgentConfig
from agent.log import JsonLog
from agent.rounds import ModelRounds
from agent.runtime import Robot
from agent.schedule import LinkSchedule
from agent.weights import Weights


class MovingRounds(ModelRounds):
    """`ModelRounds` whose round-t message is made after the robot has moved to round t's
    neighbours (``relink(t)``)."""

    def __init__(self, algo: Any, cfg: AgentConfig, relink: Any) -> None:
        super().__init__(algo, cfg)
        self._relink = relink

    def message(self, t: int, final: bool = False) -> Any:
        self._relink(t)
        return super().message(t, final)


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
        if hasattr(self.algo, "moving"):
            self.algo.moving = True  # the flood: no early stop
        #: nobody stops early, so a ``done`` token only says a neighbour's last round is
        #: over: its last state may still be on the way, and is waited for
        self._done_ends = False
        # h(0) from round 0's neighbours (a GNN's degree input, the flood's first record);
        # the classical estimator's degree bound starts from all of them (an upper bound)
        first = (
            cfg
            if self.algo.name == "classical"
            else replace(cfg, neighbors=tuple(sorted(schedule.at(0))))
        )
        self.model = MovingRounds(self.algo, first, self._relink)
        self._linked_round: int | None = None

    def _relink(self, t: int) -> None:
        """Round t's neighbours: the ones waited for, heard and stepped with."""
        if self._linked_round == t:
            return
        self._linked_round = t
        now = self.schedule.at(t)
        self.neighbors = self.records.neighbors = self.model.neighbors = now
        relink = getattr(self.algo, "relink", None)
        if relink is not None:
            relink(t, now)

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
