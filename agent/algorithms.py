"""A robot's algorithm: the exported GNN (`Learned`) or the classical power iteration.

Both give the runtime (agent/runtime.py) the same interface: ``name``, ``hidden_size`` (the
length of the state vector h on the wire), ``steps`` (the model rounds T), ``readout``
("local" or "global"), ``agreeable`` (its team estimate is a mean of per-robot readouts),
``envelope`` (what it was trained on, or None), ``start(cfg)`` (h(0)), ``step(h, heard,
absent)`` (h(t+1) from the neighbours' states heard, by id, and the ids of the live neighbours
not heard), ``round_estimate(t, h)`` (the estimate after round t, or None), ``readout_local``,
``to_estimate``, ``estimate_local`` and ``agree_value`` (what the robot puts into the agreement,
whose mean is the team's readout); and, for a model whose readout reads hop profiles
(agent/hops.py), ``ball``: the robot's `Ball` (None otherwise), whose ids go with each state.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from agent.classical import DEFAULT_ROUNDS, PowerIteration
from agent.config import AgentConfig
from agent.hops import Ball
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


class Learned:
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

    def step(
        self, h: np.ndarray, heard: Mapping[str, np.ndarray], absent: Iterable[str] = ()
    ) -> np.ndarray:
        """A neighbour not heard contributes nothing (the zero message: how it was trained)."""
        return gnn_step(self.model, h, heard)

    def round_estimate(self, t: int, h: np.ndarray) -> float | None:
        """Only the last model round's state is read out (the learned model is trained so)."""
        if t == self.steps - 1 and self.readout == "local":
            return self.estimate_local(h)
        return None

    def hops(self) -> np.ndarray | None:
        """My hop profile after the rounds so far (None for a model that reads none)."""
        if self.ball is None:
            return None
        assert self.team_size  # start() refuses a hop model without it
        return self.ball.features(self.team_size)

    def readout_local(self, h: np.ndarray) -> float:
        return float(self.model.readout_local(h, self.hops()))

    def agree_value(self, h: np.ndarray) -> float:
        """What I put into the agreement (agent/model.py `agree_value`)."""
        return float(self.model.agree_value(h, self.hops()))

    def to_estimate(self, mean: float) -> float:
        return float(self.model.to_estimate(mean))

    def estimate_local(self, h: np.ndarray) -> float:
        return self.model.estimate_local(h, self.hops())


class Classical(PowerIteration):
    """The classical estimator (agent/classical.py) as a robot's algorithm."""

    random_input = None
    ball = None

    def start(self, cfg: AgentConfig) -> np.ndarray:
        return self.initial_state(float(len(cfg.neighbors)), cfg.seed, cfg.id)


def make_algorithm(cfg: AgentConfig, weights: Weights | None) -> Any:
    """The algorithm ``cfg.estimator`` names (``weights`` loaded for "gnn")."""
    if cfg.estimator == "classical":
        return Classical(cfg.rounds or DEFAULT_ROUNDS, cfg.team_size)
    assert weights is not None
    return Learned(weights)
