"""A robot's algorithm: the exported GNN (`Learned`), the classical power iteration, or the
exact link-state flood (`FloodAlgorithm`).

All give the runtime (agent/runtime.py) the same interface: ``name``, ``hidden_size`` (the
length of the state vector h on the wire), ``steps`` (the model rounds T; the flood's most
rounds), ``readout`` ("local" or "global"), ``agreeable`` (its team estimate is a mean of
per-robot readouts), ``envelope`` (what it was trained on, or None), ``start(cfg)`` (h(0)),
``message(run, me, t, h, final)`` (what the robot sends in round t), ``step(h, heard, absent,
gone, t)`` (h(t+1) from what the neighbours sent, by id, the ids of the live neighbours not
heard, and those whose liveliness token vanished), ``stops_early`` and ``quiet()`` (True
once the robot may stop early: only the flood), ``round_extra()`` and ``final_extra()``
(fields of its own for the round and final log records), ``interval_local(h, degrees)`` and
``interval_agreed(agreed, degrees)`` (error bars, or None: agent/interval.py),
``round_estimate(t, h)`` (the estimate after round t, or None; ``partial_estimates``: those
before round T - 1 are partial, the learned model's), ``readout_local``,
``to_estimate``, ``estimate_local`` and ``agree_value`` (what the robot puts into the agreement,
whose mean is the team's readout); and, for a model whose readout reads hop profiles
(agent/hops.py), ``ball``: the robot's `Ball` (None otherwise), whose ids go with each state.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from agent import flood, wire
from agent.classical import DEFAULT_ROUNDS, PowerIteration
from agent.config import FLOOD_ROUNDS, AgentConfig
from agent.hops import Ball, hop_features
from agent.inputs import random_input
from agent.model import NumpyGNN
from agent.weights import Weights


def gnn_step(model: NumpyGNN, h: np.ndarray, heard: Mapping[str, np.ndarray]) -> np.ndarray:
    """One round: h(t+1) = update(sum of message(h_w) over the neighbours heard, h(t))."""
    if heard:
        msgs = model.message(np.stack([heard[n] for n in sorted(heard)]))
    else:
        msgs = np.zeros((0, model.hidden_size))
    return model.update(model.aggregate(msgs), h)


class _Algorithm:
    """The interface's defaults: no early stop, no fields of its own in the log, no interval."""

    ball: Ball | None = None
    #: the robot stops by itself before its last round (the flood): then a neighbour whose
    #: ``done`` token is up is not waited for (agent/runtime.py)
    stops_early = False
    #: its round estimates before the last model round are partial (the learned model's:
    #: read out early, agent/rounds.py marks them ``partial``)
    partial_estimates = False

    def quiet(self) -> bool:
        return False

    def round_extra(self) -> dict[str, Any]:
        return {}

    def final_extra(self) -> dict[str, Any]:
        return {}

    def interval_local(
        self, h: np.ndarray, degrees: Mapping[str, int]
    ) -> tuple[float, float] | None:
        return None

    # -- a robot that acts (agent/acting.py) ---------------------------------------------

    def fiedler_of(self, h: np.ndarray) -> Mapping[str, float] | None:
        """The Fiedler components I hold, by robot (mine among them), or None."""
        return None

    def others(self) -> np.ndarray | None:
        """The last known centroid of the robots out of my reach (a split team), or None."""
        return None

    def interval_agreed(
        self, agreed: float, degrees: Mapping[str, int]
    ) -> tuple[float, float] | None:
        return None


class _StateAlgorithm(_Algorithm):
    """What the GNN and the power iteration share: a state vector h on the wire, and a step
    that reads the neighbours' states and the live neighbours not heard (``state_step``)."""

    def message(self, run: str, me: str, t: int, h: np.ndarray, final: bool = False) -> Any:
        ids = None if self.ball is None else tuple(self.ball.ids())
        return wire.State(run, me, t, h, ids)

    def step(
        self,
        h: np.ndarray,
        heard: Mapping[str, np.ndarray],
        absent: Iterable[str] = (),
        gone: Iterable[str] = (),
        t: int = 0,
    ) -> np.ndarray:
        """h(t+1); ``gone`` and ``t`` are for the flood, a state algorithm needs neither."""
        return self.state_step(h, heard, absent)

    def state_step(
        self, h: np.ndarray, heard: Mapping[str, np.ndarray], absent: Iterable[str]
    ) -> np.ndarray:
        raise NotImplementedError


class Learned(_StateAlgorithm):
    """The exported gated GNN (agent/model.py) as a robot's algorithm."""

    name = "gnn"

    def __init__(self, weights: Weights) -> None:
        self.model = NumpyGNN(weights)
        self.config = weights.config
        self.steps = weights.config.steps
        self.readout = weights.config.readout
        self.hidden_size = self.model.hidden_size
        self.agreeable = self.readout == "local" or weights.config.global_pool == "readout_mean"
        self.envelope = weights.envelope
        self.random_input: np.ndarray | None = None
        self.ball: Ball | None = None
        self.team_size: int | None = None
        #: the file's error-bar calibration (agent/interval.py), or None: no interval
        self.interval = weights.interval

    def start(self, cfg: AgentConfig) -> np.ndarray:
        k = self.config.random_inputs
        self.random_input = random_input(cfg.seed, cfg.id, k) if k else None
        self.team_size = cfg.team_size
        if self.model.uses_hops:
            if not cfg.team_size:
                raise ValueError("this model takes the team size (the agent's --team-size)")
            self.ball = Ball(cfg.id, cfg.neighbors)
        return self.model.initial_state(
            float(len(cfg.neighbors)), self.random_input, size=cfg.team_size
        )

    def state_step(
        self, h: np.ndarray, heard: Mapping[str, np.ndarray], absent: Iterable[str]
    ) -> np.ndarray:
        """A neighbour not heard contributes nothing (the zero message: how it was trained)."""
        return gnn_step(self.model, h, heard)

    partial_estimates = True

    def round_estimate(self, t: int, h: np.ndarray) -> float | None:
        """The readout of h(t + 1), every round (local readout only: a global readout's
        estimate is the agreement's). Before the last model round it is partial: the model is
        trained to be read out after T rounds, and a hop model's profile has only t + 1 of
        its T ball sizes, the rest padded (`hops`)."""
        if self.readout != "local":
            return None
        return float(self.model.estimate_local(h, self.hops()))

    def hops(self) -> np.ndarray | None:
        """My hop profile after the rounds so far (None for a model that reads none): before
        round T the ball sizes s_{t+2}..s_T not yet known are padded with the last one known
        (as if my ball stopped growing), so the readout gets its T + 4 values."""
        if self.ball is None:
            return None
        assert self.team_size  # start() refuses a hop model without it
        sizes = list(self.ball.sizes)
        sizes += [sizes[-1] if sizes else 1] * (self.steps - len(sizes))
        return hop_features(np.asarray(sizes), self.team_size, float(len(self.ball.last)))

    def readout_local(self, h: np.ndarray) -> float:
        return float(self.model.readout_local(h, self.hops()))

    def agree_value(self, h: np.ndarray) -> float:
        """What I put into the agreement (agent/model.py `agree_value`)."""
        return float(self.model.agree_value(h, self.hops()))

    def to_estimate(self, mean: float) -> float:
        return float(self.model.to_estimate(mean))

    def estimate_local(self, h: np.ndarray) -> float:
        return self.model.estimate_local(h, self.hops())

    def interval_local(
        self, h: np.ndarray, degrees: Mapping[str, int]
    ) -> tuple[float, float] | None:
        """My own estimate's interval (agent/interval.py) from the team's degrees the
        agreement gathered, or None (no calibration, or no agreement)."""
        if self.interval is None or not self.team_size or not degrees:
            return None
        sizes = [] if self.ball is None else self.ball.sizes
        wide = bool(sizes) and sizes[-1] < self.team_size
        return self.interval.local(self.estimate_local(h), self.team_size, degrees.values(), wide)

    def interval_agreed(
        self, agreed: float, degrees: Mapping[str, int]
    ) -> tuple[float, float] | None:
        """The agreed estimate's interval from the degrees the agreement gathered (the same at
        every robot that holds the same ones), or None without a calibration."""
        if self.interval is None or not self.team_size or not degrees:
            return None
        return self.interval.agreed(agreed, self.team_size, degrees.values())


class Classical(_StateAlgorithm, PowerIteration):
    """The classical estimator (agent/classical.py) as a robot's algorithm."""

    random_input = None
    ball = None

    def start(self, cfg: AgentConfig) -> np.ndarray:
        self.me = cfg.id
        return self.initial_state(float(len(cfg.neighbors)), cfg.seed, cfg.id)

    state_step = PowerIteration.step

    def fiedler_of(self, h: np.ndarray) -> Mapping[str, float] | None:
        """My component alone (deflated and normalised, agent/classical.py `fiedler`); my
        neighbours' come in their messages."""
        v = self.fiedler(h)
        return None if v is None else {self.me: v}

    def step(
        self,
        h: np.ndarray,
        heard: Mapping[str, np.ndarray],
        absent: Iterable[str] = (),
        gone: Iterable[str] = (),
        t: int = 0,
        *,
        weights: Mapping[str, float] | None = None,
    ) -> np.ndarray:
        """The runtime's step (``gone``, ``t`` unused); link weights as `PowerIteration.step`
        takes them (default: the attribute ``weights``)."""
        return PowerIteration.step(self, h, heard, absent, weights=weights)


class FloodAlgorithm(_Algorithm):
    """The exact estimator (agent/flood.py) as a robot's algorithm: no state vector on the
    wire, `wire.Flood` messages instead; h is its `LinkState.state` (flood.STATE_FIELDS)."""

    name = "flood"
    stops_early = True
    readout = "local"
    hidden_size = flood.DIM
    agreeable = False  # every robot solves the whole topology: nothing to agree on
    envelope = None
    random_input = None
    ball = None

    def __init__(self, rounds: int) -> None:
        self.steps = int(rounds)
        self.links: flood.LinkState | None = None
        #: the neighbours whose ``done`` token is up (the runtime's set, kept current)
        self.finished: set[str] = set()
        #: a moving team's robots (agent/moving.py), None for a static one: never quiet (the
        #: graph may change again), and a closed component short of them estimates 0
        self.team: frozenset[str] | None = None
        #: a robot that acts (agent/acting.py): (range, start position): records carry
        #: positions and the solve is weighted (agent/flood.py)
        self.acting: tuple[float, tuple[float, ...]] | None = None

    def start(self, cfg: AgentConfig) -> np.ndarray:
        if self.acting is None:
            self.links = flood.LinkState(cfg.id, cfg.neighbors, team=self.team)
        else:
            radius, position = self.acting
            self.links = flood.LinkState(
                cfg.id, cfg.neighbors, team=self.team, radius=radius, position=position
            )
        return self.links.state()

    def move(self, position: tuple[float, ...]) -> None:
        """A robot that acts: where I am this round (my record carries it)."""
        self._db().move(position)

    def fiedler_of(self, h: np.ndarray) -> Mapping[str, float] | None:
        return self._db().fiedler or None

    def others(self) -> np.ndarray | None:
        return self._db().others_centroid()

    def _db(self) -> flood.LinkState:
        assert self.links is not None, "start() first"
        return self.links

    def message(self, run: str, me: str, t: int, h: np.ndarray, final: bool = False) -> Any:
        return self._db().message(run, t, final)

    def step(
        self,
        h: np.ndarray,
        heard: Mapping[str, Any],
        absent: Iterable[str] = (),
        gone: Iterable[str] = (),
        t: int = 0,
    ) -> np.ndarray:
        db = self._db()
        db.step(t, heard, gone, self.finished)
        return db.state()

    def quiet(self) -> bool:
        return self.team is None and self._db().quiet()

    def relink(self, t: int, neighbors: frozenset[str], gone: frozenset[str]) -> None:
        """A moving team's neighbours of round t, those dead among them not linked
        (agent/flood.py `LinkState.relink`)."""
        self._db().relink(t, neighbors, gone)

    def round_extra(self) -> dict[str, Any]:
        db = self._db()
        return {"closed": db.closed, "component": len(db.component), "records": len(db.db)}

    def final_extra(self) -> dict[str, Any]:
        db = self._db()
        return {
            "closed": db.closed,
            "exact_round": db.exact_round,
            "component": list(db.component),
            "links": db.links_held,
            "records": len(db.db),
            "rewinds": db.rewinds,
        }

    def round_estimate(self, t: int, h: np.ndarray) -> float | None:
        return self._db().estimate

    def estimate_local(self, h: np.ndarray) -> float | None:  # type: ignore[override]
        return self._db().estimate

    readout_local = estimate_local

    def agree_value(self, h: np.ndarray) -> float:
        raise NotImplementedError("the flood estimator has no agreement")

    @staticmethod
    def to_estimate(mean: float) -> float:
        return float(mean)


def make_algorithm(cfg: AgentConfig, weights: Weights | None) -> Any:
    """The algorithm ``cfg.estimator`` names (``weights`` loaded for "gnn")."""
    if cfg.estimator == "classical":
        return Classical(cfg.rounds or DEFAULT_ROUNDS, cfg.team_size)
    if cfg.estimator == "flood":
        return FloodAlgorithm(cfg.rounds or FLOOD_ROUNDS)
    assert weights is not None
    return Learned(weights)
