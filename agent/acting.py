"""A robot that acts: it moves itself, each round, at the velocity its controller gives.

`ActingRobot` is agent/runtime.py `Robot` with a body: a position p (from ``--start``), a
goal, a speed limit and a controller (agent/control.py: ``goal`` or ``connectivity``). Time
is the round clock: round t happens at t x ``--period-ms`` (dt = the period). Round t:

1. my message carries my position p(t) (and my Fiedler component, wire ``pos`` and
   ``fiedler``); a flood robot's own record carries p(t) too (`LinkState.move`);
2. I wait for every live robot of the team that can be in range (my ``--neighbors`` are the
   whole team; who is in range is known only from the positions in this round's messages):
   `Body.reach`, those whose last heard position is within R + V dt x the rounds since of
   mine. What a robot out of reach sends is read for its position only (wire.Inbox.far);
3. my neighbours of round t are those within ``--range`` of me: N(t) = {j : |p_i(t) -
   p_j(t)| < R} (agent/radio.py, the unit disk), from the positions their round-t messages
   carry; a live robot whose message did not come (dropped, late) counts by its last
   position heard. Both ends of a link compute it from the same two positions, so a link
   comes and goes in the same round at both (a lost message can make it one-sided for a
   round, as a lost state does on a static link). Messages from robots out of range are
   not heard: the estimator steps with N(t)'s only (they are the radio's reach; the round
   record's ``heard`` lists them);
4. the estimator steps on round t's graph: the flood relinks to N(t) and takes their
   records (weighted: agent/flood.py), the classical estimator steps with the link weights
   w(d_ij) of agent/radio.py `link_weight`;
5. the controller computes my velocity u(t) (in round 0, which only tells who is in range,
   with no estimate: a connectivity controller holds still) from my position, my goal, my
   estimate of the weighted lambda_2, my Fiedler component and my neighbours' (their
   positions from their messages), and, once my team is split (estimate 0), the last
   known centroid of the robots out of my reach (the flood's records hold their
   positions), or, when every robot I know is in my component and its lambda_2 is still 0
   (it hangs on links at the range, whose weight is 0), the centroid of my neighbours; then
   p(t + 1) = p(t) + dt u(t), |u| <= ``--speed-max``.

Each round record adds ``neighbors`` (N(t)), ``pos`` (p(t)), ``vel`` (u(t)), ``fiedler`` and
``mode`` (`mode_of`: ``goal``, ``connect``: the connectivity term is on, ``reconnect``:
split, going to the others, ``wait``: no estimate yet); the final record adds ``pos`` (where
I ended) and ``goal``. No agreement rounds (the team moves on: there is no one graph to agree
on), no early stop.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import zenoh

from agent.config import AgentConfig
from agent.control import Controller, Sense, integrate, saturate
from agent.log import JsonLog
from agent.radio import link_weight
from agent.rounds import ModelRounds
from agent.runtime import Robot

Point = tuple[float, ...]


def mode_of(controller: Any, estimate: float | None, others: np.ndarray | None) -> str:
    """What the controller does this round: ``goal`` (the goal alone), ``connect`` (the
    connectivity term on), ``reconnect`` (split: toward the others) or ``wait`` (no estimate
    yet, or split with no other robot known: a connectivity controller holds still)."""
    if controller.kind == "goal":
        return "goal"
    if estimate is None:
        return "wait"
    if estimate <= 0.0:
        return "wait" if others is None else "reconnect"
    return "connect" if estimate < controller.params.threshold else "goal"


class Body:
    """Where I am and what I know of the others' positions and Fiedler components."""

    def __init__(self, cfg: AgentConfig) -> None:
        assert cfg.start is not None and cfg.goal is not None and cfg.range is not None
        assert cfg.speed_max is not None and cfg.controller is not None
        self.me, self.radius, self.speed = cfg.id, float(cfg.range), float(cfg.speed_max)
        self.p = np.array(cfg.start, dtype=np.float64)
        self.goal = np.array(cfg.goal, dtype=np.float64)
        self.dt = cfg.period_ms / 1e3
        self.u = np.zeros_like(self.p)
        self.controller: Any
        if cfg.controller == "learned":  # agent/policy.py: the same velocity(sense)
            from agent.policy import LearnedController

            assert cfg.policy is not None
            self.controller = LearnedController(cfg.policy, self.radius, float(cfg.speed_max))
        else:
            self.controller = Controller(
                cfg.controller, self.radius, float(cfg.speed_max), period=self.dt
            )
        #: the last position (and Fiedler component) heard from each robot, and its round
        self.known: dict[str, tuple[np.ndarray, float | None]] = {}
        self.heard_in: dict[str, int] = {}
        self.fiedler: float | None = None
        self.mode = "goal"

    def hear(self, t: int, acts: Mapping[str, tuple[Point, float | None]]) -> None:
        """The positions (and Fiedler components) that round t's messages carried."""
        for j, (pos, f) in acts.items():
            self.known[j] = (np.asarray(pos, dtype=np.float64), f)
            self.heard_in[j] = t

    def reach(self, t: int, live: set[str]) -> frozenset[str]:
        """The live robots that can be in range of me in round t: every robot moves at most
        V dt a round (V = ``--speed-max``, the mission's one speed limit; `act` keeps mine
        to it), so one last heard in round r at q is out of range when |q - p(t)| - V dt (t -
        r) >= R; those never heard are in reach."""
        out = set()
        step = self.speed * self.dt
        for j in live - {self.me}:
            known = self.known.get(j)
            if known is None:
                out.add(j)
                continue
            gap = float(np.linalg.norm(known[0] - self.p)) - step * (t - self.heard_in[j])
            if gap < self.radius * (1 + 1e-9):  # a rounding's slack
                out.add(j)
        return frozenset(out)

    def in_range(self, live: set[str]) -> frozenset[str]:
        """N(t): the live robots whose position (this round's, else the last heard) is
        within range of mine."""
        return frozenset(
            j
            for j, (pos, _) in self.known.items()
            if j in live and float(np.linalg.norm(pos - self.p)) < self.radius
        )

    def weights(self, around: frozenset[str]) -> dict[str, float]:
        """w(d_ij) of my links (agent/radio.py `link_weight`)."""
        return {
            j: float(link_weight(float(np.linalg.norm(self.known[j][0] - self.p)), self.radius))
            for j in sorted(around)
        }

    def act(
        self, estimate: float | None, fiedler: Mapping[str, float] | None,
        around: frozenset[str], others: np.ndarray | None,
    ) -> None:  # fmt: skip
        """The controller's velocity, then the move (dt = the period). The Fiedler
        components are the estimator's where it holds them (the flood solves the whole
        component: one vector, one sign), else those the neighbours' messages carried."""
        held = dict(fiedler or {})
        self.fiedler = held.get(self.me)
        neighbours = {j: (self.known[j][0], held.get(j, self.known[j][1])) for j in sorted(around)}
        sense = Sense(self.p.copy(), self.goal, estimate, self.fiedler, neighbours, others)
        # the speed limit, whatever the controller says (`reach` counts on it)
        self.u = saturate(np.asarray(self.controller.velocity(sense), np.float64), self.speed)
        self.mode = mode_of(self.controller, estimate, others)
        self.p = integrate(self.p, self.u, self.dt)


class ActingRounds(ModelRounds):
    """`ModelRounds` whose messages carry my position, and whose step ends with a move."""

    def __init__(self, algo: Any, cfg: AgentConfig, body: Body) -> None:
        # h(0): the flood has no link before round 0; the classical estimator's degree bound
        # starts from the whole team (an upper bound: anyone may come in range)
        super().__init__(algo, cfg if algo.name == "classical" else replace(cfg, neighbors=()))
        self.body = body
        self.gone: frozenset[str] = frozenset()  # robots of the team now dead
        self._sent: list[float] = body.p.tolist()

    def message(self, t: int, final: bool = False) -> Any:
        self._sent = self.body.p.tolist()
        move = getattr(self.algo, "move", None)
        if move is not None:  # the flood: my record carries where I am
            move(tuple(self._sent))
        msg: Any = super().message(t, final)
        return replace(msg, pos=tuple(self._sent), fiedler=self.body.fiedler)

    def step(
        self, t: int, got: Mapping[str, Any], alive: set[str], balls: Mapping[str, Any]
    ) -> None:
        """h(t+1) on round t's graph (``neighbors``: N(t)), then the move."""
        absent = [n for n in self.neighbors - set(got) if n in alive]
        self.h = self.algo.step(self.h, got, absent, sorted(self.gone), t)
        # round 0 only tells who is in range (no record lists a link yet): no estimate
        estimate = self.algo.round_estimate(t, self.h) if t else None
        fiedler = self.algo.fiedler_of(self.h)
        others = self.algo.others() if estimate == 0.0 else None
        if estimate == 0.0 and others is None and self.neighbors:
            # everyone I know is in my component, yet its lambda_2 is 0: it hangs on links
            # at the range (weight 0, agent/radio.py): close in on my neighbours
            others = np.mean([self.body.known[j][0] for j in sorted(self.neighbors)], axis=0)
        self.body.act(estimate, fiedler, self.neighbors, others)

    def fields(self, t: int) -> dict[str, Any]:
        out = super().fields(t)
        body = self.body
        out.update(pos=self._sent, vel=body.u.tolist(), fiedler=body.fiedler, mode=body.mode)
        return out


class ActingRobot(Robot):
    """A `Robot` that moves itself (module docstring)."""

    def __init__(
        self, cfg: AgentConfig, weights: Any, log: JsonLog, zconf: zenoh.Config
    ) -> None:  # fmt: skip
        super().__init__(cfg, None, log, zconf)
        self.team = frozenset(cfg.neighbors) | {cfg.id}
        self.body = Body(cfg)
        self.agree_rounds = 0  # the team moves on: no one graph to agree on
        self._done_ends = False  # nobody stops early
        if self.algo.name == "flood":
            self.algo.team = self.team
            self.algo.acting = (self.body.radius, tuple(self.body.p.tolist()))
        self.model: ActingRounds = ActingRounds(self.algo, cfg, self.body)
        self.records.neighbors = frozenset()
        #: round -> the robots that could be in range then (`Body.reach`): those waited
        #: for; what the others send is read for its position only (wire.Inbox.far)
        self.reach_of: dict[int, frozenset[str]] = {}
        self.reach: frozenset[str] = frozenset(self.team - {cfg.id})
        self.inbox.far = self._far

    def _far(self, sender: str, t: int) -> bool:
        reach = self.reach_of.get(t)
        return reach is not None and sender not in reach

    def _waits_for(self) -> frozenset[str]:
        return self.reach

    def _exchange(self, t: int, payload: bytes) -> tuple[dict[str, Any], float]:
        """Round t with the live robots in reach (`Body.reach`, from the positions heard up
        to now); what it returns is what N(t) (the robots in range) sent."""
        body = self.body
        body.hear(t, self.inbox.acts(t))  # round t's messages already in (sent ahead of me)
        self.reach = self.reach_of[t] = body.reach(t, set(self.alive))
        for r in [r for r in self.reach_of if r < t - 8]:
            del self.reach_of[r]
        got, begin = super()._exchange(t, payload)
        body.hear(t, self.inbox.acts(t))
        around = body.in_range(set(self.alive))
        # every robot of the team whose token vanished: buried by all who see it go (a
        # group split off learns of a kill in the other, and leaves it out of its centroid)
        gone = frozenset(self.team - {self.cfg.id} - set(self.alive))
        self.model.gone = gone
        self.records.neighbors = self.model.neighbors = around
        if self.algo.name == "classical":  # this round's link weights (agent/classical.py)
            self.algo.weights = body.weights(around)
        relink = getattr(self.algo, "relink", None)
        if relink is not None:
            relink(t, around, gone)
        return {j: m for j, m in got.items() if j in around}, begin

    def _round_record(self, kind: str, t: int, got: dict[str, Any], begin: float) -> dict:
        record = super()._round_record(kind, t, got, begin)
        record["neighbors"] = sorted(self.model.neighbors)
        record["reach"] = len(self.reach)
        return record

    def _fields(self) -> dict[str, Any]:
        fields = super()._fields()
        fields["pos"] = self.body.p.tolist()
        fields["goal"] = self.body.goal.tolist()
        fields["far"] = self.inbox.far_count
        return fields
