"""The gated GNN in numpy: the same step functions, names and order as trainer/model.py.

One robot v runs, for t = 0 .. T-1::

    h_v(0)   = initial_state(degree_v)                    # [1, deg, 0, ..., 0]
    msg_w    = message(h_w(t))     on every neighbour w   # W_m h + b_m, computed by the sender
    m_v      = aggregate([msg_w])                         # sum over neighbours
    h_v(t+1) = update(m_v, h_v(t))                        # GRU cell, PyTorch gate order (r, z, n)

then ``readout_local(h_v(T))`` (one estimate per robot) or, where all final states
are gathered, ``readout_global([h_v(T)])`` (mean over robots, then the same MLP).
All maths in float64.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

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

    @property
    def hidden_size(self) -> int:
        return self.config.hidden_size

    def initial_state(self, degree: np.ndarray | float) -> np.ndarray:
        """h(0) from what a robot observes locally: its feature vector, zero-padded."""
        deg = np.asarray(degree, dtype=np.float64)
        feats = {"one": np.ones_like(deg), "degree": deg}
        h = np.zeros(deg.shape + (self.hidden_size,))
        for i, name in enumerate(self.config.features):
            h[..., i] = feats[name]
        return h

    def message(self, h: np.ndarray) -> np.ndarray:
        """The message a robot sends: a linear transform of its own state."""
        return h @ self.w_msg.T + self.b_msg

    @staticmethod
    def aggregate(messages: Sequence[np.ndarray] | np.ndarray, hidden_size: int) -> np.ndarray:
        """Sum of the neighbours' messages (zeros when none arrived)."""
        if len(messages) == 0:
            return np.zeros(hidden_size)
        return np.sum(np.asarray(messages, dtype=np.float64), axis=0)

    def update(self, m: np.ndarray, h: np.ndarray) -> np.ndarray:
        """GRU cell exactly as torch.nn.GRUCell: gates stacked (r, z, n)."""
        gi = m @ self.w_ih.T + self.b_ih
        gh = h @ self.w_hh.T + self.b_hh
        hs = self.hidden_size
        r = _sigmoid(gi[..., :hs] + gh[..., :hs])
        z = _sigmoid(gi[..., hs : 2 * hs] + gh[..., hs : 2 * hs])
        n = np.tanh(gi[..., 2 * hs :] + r * gh[..., 2 * hs :])
        return (1.0 - z) * n + z * h

    def _mlp(self, x: np.ndarray) -> np.ndarray:
        hid = np.maximum(x @ self.w_r1.T + self.b_r1, 0.0)
        return (hid @ self.w_r2.T + self.b_r2)[..., 0]

    def readout_local(self, h: np.ndarray) -> np.ndarray | float:
        """One robot's estimate of lambda_2 from its final state."""
        out = self._mlp(h)
        return float(out) if np.ndim(out) == 0 else out

    def readout_global(self, states: Sequence[np.ndarray] | np.ndarray) -> float:
        """The team's estimate from all final states [n, H].

        ``global_pool`` "mean": the mean over robots, then the MLP; "readout_mean": the MLP on
        each robot's state, then the mean over robots.
        """
        h = np.asarray(states, dtype=np.float64)
        if self.config.global_pool == "readout_mean":
            return float(np.mean(self._mlp(h)))
        return float(self._mlp(np.mean(h, axis=0)))

    def run_graph(self, adjacency: np.ndarray) -> np.ndarray:
        """All robots of one graph at once (reference for tests): per-robot estimates.

        For a global model every entry is the one team estimate.
        """
        a = np.asarray(adjacency, dtype=np.float64)
        h = self.initial_state(a.sum(axis=1))
        for _ in range(self.config.steps):
            h = self.update(a @ self.message(h), h)
        if self.config.readout == "global":
            return np.full(a.shape[0], self.readout_global(h))
        return np.asarray(self.readout_local(h))
