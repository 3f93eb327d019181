"""The gated GNN in numpy: the same step functions, names and order as trainer/model.py.

One robot v runs, for t = 0 .. T-1::

    h_v(0)   = initial_state(degree_v, u_v)               # [features, 0, ..., 0]
    msg_w    = message(h_w(t))     on every neighbour w   # W_m h + b_m, computed by the sender
    m_v      = aggregate([msg_w])                         # sum (or mean) over neighbours
    h_v(t+1) = update(m_v, h_v(t))                        # GRU cell, PyTorch gate order (r, z, n)

then ``readout_local(h_v(T))`` (one readout per robot; ``to_estimate`` turns it into the
estimate: itself, or its exp for a log-output model) or, where all final states are
gathered, ``readout_global([h_v(T)])`` (the team's estimate). ``u_v`` is the robot's
random input (agent/inputs.py), used only by models with the "random" feature. A model
with ``readout_inputs: ["hops"]`` reads out from h_v(T) concatenated with the robot's hop
profile (agent/hops.py): ``readout_local(h, hops)``.
All maths in float64.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agent import hops as hop
from agent.weights import ModelConfig, Weights


def _sigmoid(x: np.ndarray) -> np.ndarray:
    return 0.5 * (1.0 + np.tanh(0.5 * x))


class NumpyGNN:
    """Step functions of the exported model; every method works on one or many robots."""

    def __init__(self, weights: Weights) -> None:
        self.config: ModelConfig = weights.config
        t = weights.tensors
        self.w_msg, self.b_msg = t["message.weight"], t["message.bias"]
        self.w_ih, self.w_hh = t["gru.weight_ih"], t["gru.weight_hh"]
        self.b_ih, self.b_hh = t["gru.bias_ih"], t["gru.bias_hh"]
        self.w_r1, self.b_r1 = t["readout.hidden.weight"], t["readout.hidden.bias"]
        self.w_r2, self.b_r2 = t["readout.out.weight"], t["readout.out.bias"]
        self.team = (
            tuple(
                t[f"team.{n}"] for n in ("hidden.weight", "hidden.bias", "out.weight", "out.bias")
            )
            if weights.config.team_readout
            else None
        )

    @property
    def hidden_size(self) -> int:
        return self.config.hidden_size

    @property
    def uses_random(self) -> bool:
        return self.config.random_inputs > 0

    @property
    def uses_size(self) -> bool:
        return "log_size" in self.config.features

    def initial_state(
        self,
        degree: np.ndarray | float,
        rand: np.ndarray | None = None,
        size: int | None = None,
    ) -> np.ndarray:
        """h(0) from what a robot observes locally: its feature vector, zero-padded.

        ``rand`` [..., k]: the robot's k random inputs (agent/inputs.py), for a model that
        lists the "random" feature k times; the j-th "random" feature takes ``rand[..., j]``.
        ``size``: the team size n, for a model with the "log_size" input.
        """
        deg = np.asarray(degree, dtype=np.float64)
        if self.uses_size and (size is None or size < 1):
            raise ValueError("this model takes the team size (the agent's --team-size)")
        k = self.config.random_inputs
        if k:
            if rand is None:
                raise ValueError("this model takes each robot's random inputs (agent/inputs.py)")
            rand = np.asarray(rand, dtype=np.float64)
            if rand.shape != deg.shape + (k,):
                raise ValueError(f"random inputs of shape {rand.shape}, need {deg.shape + (k,)}")
        h = np.zeros(deg.shape + (self.hidden_size,))
        j = 0
        for i, name in enumerate(self.config.features):
            if name == "one":
                h[..., i] = 1.0
            elif name == "degree":
                h[..., i] = deg
            elif name == "log_degree":
                h[..., i] = np.log(np.maximum(deg, 1.0))
            elif name == "log_size":
                h[..., i] = np.log(float(size))  # type: ignore[arg-type]
            else:
                h[..., i] = rand[..., j]  # type: ignore[index]
                j += 1
        return h

    def message(self, h: np.ndarray) -> np.ndarray:
        """The message a robot sends: a linear transform of its own state."""
        return h @ self.w_msg.T + self.b_msg

    def aggregate(self, messages: Sequence[np.ndarray] | np.ndarray) -> np.ndarray:
        """Sum (or, for aggregation "mean", mean) of the messages that arrived; zeros if none."""
        if len(messages) == 0:
            return np.zeros(self.hidden_size)
        total = np.sum(np.asarray(messages, dtype=np.float64), axis=0)
        return total / len(messages) if self.config.aggregation == "mean" else total

    def operator(self, adjacency: np.ndarray) -> np.ndarray:
        """The matrix form of `aggregate` for a whole graph (rows divided by degree: mean)."""
        a = np.asarray(adjacency, dtype=np.float64)
        if self.config.aggregation == "mean":
            return a / np.maximum(a.sum(axis=1, keepdims=True), 1.0)
        return a

    def update(self, m: np.ndarray, h: np.ndarray) -> np.ndarray:
        """GRU cell exactly as torch.nn.GRUCell: gates stacked (r, z, n)."""
        gi = m @ self.w_ih.T + self.b_ih
        gh = h @ self.w_hh.T + self.b_hh
        hs = self.hidden_size
        r = _sigmoid(gi[..., :hs] + gh[..., :hs])
        z = _sigmoid(gi[..., hs : 2 * hs] + gh[..., hs : 2 * hs])
        n = np.tanh(gi[..., 2 * hs :] + r * gh[..., 2 * hs :])
        return (1.0 - z) * n + z * h

    def _mlp(self, x: np.ndarray, layers: tuple[np.ndarray, ...] | None = None) -> np.ndarray:
        """Linear -> ReLU -> Linear: the readout's layers, or ``layers`` (the team readout)."""
        w1, b1, w2, b2 = layers or (self.w_r1, self.b_r1, self.w_r2, self.b_r2)
        hid = np.maximum(x @ w1.T + b1, 0.0)
        return (hid @ w2.T + b2)[..., 0]

    @property
    def uses_hops(self) -> bool:
        return self.config.uses_hops

    def readout_local(self, h: np.ndarray, hops: np.ndarray | None = None) -> np.ndarray | float:
        """One robot's readout from its final state: lambda_2, or ln(lambda_2) (output "log").

        ``hops`` [..., T + 4]: the robot's hop profile (agent/hops.py `hop_features`), for a
        model whose readout reads it (and ignored by one that does not)."""
        out = self._mlp(self._readout_input(h, hops))
        return float(out) if np.ndim(out) == 0 else out

    def agree_value(self, h: np.ndarray, hops: np.ndarray | None = None) -> np.ndarray | float:
        """What a robot puts into the agreement, whose mean is the team's readout: its local
        readout or, for a model with ``team_readout``, its team readout MLP's output."""
        if self.team is None:
            return self.readout_local(h, hops)
        out = self._mlp(self._readout_input(h, hops), self.team)
        return float(out) if np.ndim(out) == 0 else out

    def _readout_input(self, h: np.ndarray, hops: np.ndarray | None) -> np.ndarray:
        x = np.asarray(h, dtype=np.float64)
        if self.uses_hops:
            if hops is None:
                raise ValueError("this model reads each robot's hop profile (agent/hops.py)")
            extra = np.asarray(hops, dtype=np.float64)
            want = x.shape[:-1] + (hop.width(self.config.steps),)
            if extra.shape != want:
                raise ValueError(f"hop profile of shape {extra.shape}, need {want}")
            x = np.concatenate([x, extra], axis=-1)
        return x

    def hop_inputs(self, adjacency: np.ndarray) -> np.ndarray | None:
        """The hop profiles [..., n, T + 4] of fault-free teams, or None for a model that
        does not read them."""
        return hop.graph_features(adjacency, self.config.steps) if self.uses_hops else None

    def to_estimate(self, readout: np.ndarray | float) -> np.ndarray | float:
        """A readout as a lambda_2 estimate: itself, or its exp for output "log" (never < 0)."""
        return np.exp(readout) if self.config.output == "log" else readout

    def estimate_local(self, h: np.ndarray, hops: np.ndarray | None = None) -> float:
        """One robot's lambda_2 estimate from its final state (and hop profile)."""
        return float(self.to_estimate(self.readout_local(h, hops)))

    def readout_global(self, states: Sequence[np.ndarray] | np.ndarray) -> float:
        """The team's lambda_2 estimate from all final states [n, H].

        ``global_pool`` "mean": the mean over robots, then the MLP; "readout_mean": the MLP on
        each robot's state, then the mean over robots (of the readouts: for a log-output
        model the estimate is exp of the mean log, the geometric mean).
        """
        h = np.asarray(states, dtype=np.float64)
        if self.config.global_pool == "readout_mean":
            return float(self.to_estimate(np.mean(self._mlp(h))))
        return float(self.to_estimate(self._mlp(np.mean(h, axis=0))))

    def final_states(self, adjacency: np.ndarray, rand: np.ndarray | None = None) -> np.ndarray:
        """h(T) [n, H] of every robot of one graph at once (the batch form of the rounds)."""
        a = np.asarray(adjacency, dtype=np.float64)
        h = self.initial_state(a.sum(axis=1), rand, size=a.shape[0])
        op = self.operator(a)
        for _ in range(self.config.steps):
            h = self.update(op @ self.message(h), h)
        return h

    def run_graph(self, adjacency: np.ndarray, rand: np.ndarray | None = None) -> np.ndarray:
        """All robots of one graph at once (reference for tests): per-robot estimates.

        For a global model every entry is the one team estimate. ``rand``: the robots'
        random inputs [n, k] in row order (agent/inputs.py), for a model that takes them.
        """
        h = self.final_states(adjacency, rand)
        if self.config.readout == "global":
            return np.full(h.shape[0], self.readout_global(h))
        readout = self.readout_local(h, self.hop_inputs(adjacency))
        return np.asarray(self.to_estimate(readout))
