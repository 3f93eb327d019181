"""The gated GNN in PyTorch; agent/model.py mirrors it step for step in numpy.

    h_v(0)   = initial_state(deg_v, u_v)       [features, 0, ..., 0] (local information only:
                                               1, deg, ln deg, a random u_v in [0, 1),
                                               ln n of the team size n)
    msg      = message(h)                      W_m h + b_m          (linear transform of sender)
    m_v      = aggregate(adj, msg)             sum (or mean) over neighbours (adj @ msg)
    h_v(t+1) = update(m_v, h_v(t))             torch.nn.GRUCell, gates (r, z, n)
    local:   y_v = readout_local(h_v(T))       Linear -> ReLU -> Linear, one value per robot
                                               (readout_inputs ["hops"]: of [h_v(T), the
                                               robot's hop profile], agent/hops.py)
    global:  y   = readout_global(h(T))        mean over robots, then the same MLP
                                               (global_pool "readout_mean": the MLP on each
                                               robot, then the mean over robots)

With ``output`` "log" the readout is ln(lambda_2) and the estimate its exp (`estimate`).

Batches hold graphs of one size, so ``adj`` is dense [B, n, n] and needs no mask.
The message matrix is tied across the T steps, as in the reference GGNN code.

``propagate_reference`` is that loop of step functions, written out. ``forward`` runs the
same function through trainer/propagate.py (one fused autograd Function, about 1.5x faster
on CPU, equal to float rounding) unless ``fused`` is False or bfloat16 autocast is on.
"""

from __future__ import annotations

import math

import torch
from torch import nn

from agent.hops import graph_features
from agent.weights import ModelConfig
from trainer.propagate import propagate as fused_propagate


class GatedGNN(nn.Module):
    """Gated graph neural network estimating lambda_2 (local or global readout)."""

    fused: bool = True  # use trainer/propagate.py in forward (not a parameter)
    bf16_gemm: bool = False  # bfloat16 GEMM operands inside the fused path (not a parameter)

    def __init__(self, config: ModelConfig) -> None:
        super().__init__()
        self.config = config
        h, r = config.hidden_size, config.readout_hidden
        self.message_fn = nn.Linear(h, h)
        self.gru = nn.GRUCell(h, h)
        self.readout_hidden = nn.Linear(config.readout_width, r)
        self.readout_out = nn.Linear(r, 1)
        if config.team_readout:  # a second readout: its mean over the robots is the team's
            self.team_hidden = nn.Linear(config.readout_width, r)
            self.team_out = nn.Linear(r, 1)

    @property
    def uses_random(self) -> bool:
        return self.config.random_inputs > 0

    def input_features(
        self, degree: torch.Tensor, rand: torch.Tensor | None = None
    ) -> torch.Tensor:
        """The locally observable features [..., F] that start h(0).

        ``rand`` [..., k]: each robot's k uniform [0, 1) inputs (agent/inputs.py), one per
        "random" feature; drawn from torch's generator when the model needs them and none
        are given.
        """
        k = self.config.random_inputs
        if k and rand is None:
            rand = torch.rand(degree.shape + (k,), dtype=degree.dtype)
        cols, j = [], 0
        for name in self.config.features:
            if name == "one":
                cols.append(torch.ones_like(degree))
            elif name == "degree":
                cols.append(degree)
            elif name == "log_degree":
                cols.append(torch.log(degree.clamp(min=1.0)))
            elif name == "log_size":  # batches hold graphs of one size, unpadded: n robots
                cols.append(torch.full_like(degree, math.log(degree.shape[-1])))
            else:
                cols.append(rand[..., j].to(degree.dtype))  # type: ignore[index]
                j += 1
        return torch.stack(cols, dim=-1)

    def initial_state(self, degree: torch.Tensor, rand: torch.Tensor | None = None) -> torch.Tensor:
        h = self.input_features(degree, rand)
        return torch.nn.functional.pad(h, (0, self.config.hidden_size - h.shape[-1]))

    def message(self, h: torch.Tensor) -> torch.Tensor:
        return self.message_fn(h)

    def operator(self, adj: torch.Tensor) -> torch.Tensor:
        """The matrix that aggregates: adj (sum) or adj with rows divided by degree (mean)."""
        if self.config.aggregation == "mean":
            return adj / adj.sum(dim=-1, keepdim=True).clamp(min=1.0)
        return adj

    @staticmethod
    def aggregate(op: torch.Tensor, msg: torch.Tensor) -> torch.Tensor:
        return torch.bmm(op, msg)

    def update(self, m: torch.Tensor, h: torch.Tensor) -> torch.Tensor:
        shape = h.shape
        return self.gru(m.reshape(-1, shape[-1]), h.reshape(-1, shape[-1])).reshape(shape)

    def _mlp(self, x: torch.Tensor) -> torch.Tensor:
        return self.readout_out(torch.relu(self.readout_hidden(x))).squeeze(-1)

    def readout_local(self, h: torch.Tensor, hops: torch.Tensor | None = None) -> torch.Tensor:
        """Per-robot readouts; ``hops`` [..., n, T + 4]: the hop profiles (agent/hops.py), for
        a model whose readout reads them."""
        return self._mlp(self._readout_input(h, hops))

    def _readout_input(self, h: torch.Tensor, hops: torch.Tensor | None) -> torch.Tensor:
        if not self.config.uses_hops:
            return h
        if hops is None:
            raise ValueError("this model reads each robot's hop profile (agent/hops.py)")
        return torch.cat([h, hops.to(h.dtype)], dim=-1)

    def readouts(
        self, adj: torch.Tensor, rand: torch.Tensor | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """([B, n] local readouts, [B, n] what every robot puts into the agreement, whose mean
        is the team's readout: the local readouts, or the team readout's outputs), from one
        propagation (local-readout models)."""
        h = self.propagate(adj, rand)
        x = self._readout_input(h, self.hop_inputs(adj))
        local = self._mlp(x)
        if not self.config.team_readout:
            return local, local
        return local, self.team_out(torch.relu(self.team_hidden(x))).squeeze(-1)

    def agree_values(self, adj: torch.Tensor, rand: torch.Tensor | None = None) -> torch.Tensor:
        """[B, n] what every robot puts into the agreement (`readouts`)."""
        return self.readouts(adj, rand)[1]

    def hop_inputs(self, adj: torch.Tensor) -> torch.Tensor | None:
        """The hop profiles of fault-free teams (agent/hops.py, numpy), or None."""
        if not self.config.uses_hops:
            return None
        return torch.from_numpy(graph_features(adj.detach().cpu().numpy(), self.config.steps))

    def readout_global(self, h: torch.Tensor) -> torch.Tensor:
        if self.config.global_pool == "readout_mean":
            return self._mlp(h).mean(dim=-1)
        return self._mlp(h.mean(dim=-2))

    def propagate_reference(
        self, adj: torch.Tensor, rand: torch.Tensor | None = None
    ) -> torch.Tensor:
        """h(T) [B, n, H] by the step functions, one after another."""
        h = self.initial_state(adj.sum(dim=-1), rand)
        op = self.operator(adj)
        for _ in range(self.config.steps):
            h = self.update(self.aggregate(op, self.message(h)), h)
        return h

    def propagate(self, adj: torch.Tensor, rand: torch.Tensor | None = None) -> torch.Tensor:
        """h(T) [B, n, H]: the fused path where it applies, else the reference loop."""
        if not self.fused or adj.requires_grad or torch.is_autocast_enabled("cpu"):
            return self.propagate_reference(adj, rand)
        feats = self.input_features(adj.sum(dim=-1), rand)
        op = self.operator(adj)
        return fused_propagate(
            op, feats, self.message_fn, self.gru, self.config.steps, self.bf16_gemm
        )

    def forward(self, adj: torch.Tensor, rand: torch.Tensor | None = None) -> torch.Tensor:
        """adj [B, n, n] -> readouts [B, n] (local) or [B] (global): lambda_2, or its log."""
        h = self.propagate(adj, rand)
        if self.config.readout == "global":
            return self.readout_global(h)
        return self.readout_local(h, self.hop_inputs(adj))

    def to_estimate(self, out: torch.Tensor) -> torch.Tensor:
        """Readout -> lambda_2 estimate (exp for a log-output model)."""
        return out.exp() if self.config.output == "log" else out

    def estimate(self, adj: torch.Tensor, rand: torch.Tensor | None = None) -> torch.Tensor:
        """adj [B, n, n] -> lambda_2 estimates [B, n] (local) or [B] (global)."""
        return self.to_estimate(self(adj, rand))

    def loss(self, out: torch.Tensor, lam2: torch.Tensor) -> torch.Tensor:
        """The paper's L2 on lambda_2, or the same on ln(lambda_2) for a log-output model."""
        if self.config.output == "log":
            return l2_loss(out, lam2.log())
        return l2_loss(out, lam2)

    def export_tensors(self) -> dict[str, torch.Tensor]:
        """The tensors under the names of the weights file (agent/weights.py)."""
        return {
            "message.weight": self.message_fn.weight,
            "message.bias": self.message_fn.bias,
            "gru.weight_ih": self.gru.weight_ih,
            "gru.weight_hh": self.gru.weight_hh,
            "gru.bias_ih": self.gru.bias_ih,
            "gru.bias_hh": self.gru.bias_hh,
            "readout.hidden.weight": self.readout_hidden.weight,
            "readout.hidden.bias": self.readout_hidden.bias,
            "readout.out.weight": self.readout_out.weight,
            "readout.out.bias": self.readout_out.bias,
            **(
                {
                    "team.hidden.weight": self.team_hidden.weight,
                    "team.hidden.bias": self.team_hidden.bias,
                    "team.out.weight": self.team_out.weight,
                    "team.out.bias": self.team_out.bias,
                }
                if self.config.team_readout
                else {}
            ),
        }


def errors(pred: torch.Tensor, lam2: torch.Tensor) -> torch.Tensor:
    """Per-graph mean absolute error over robots; the paper's L1 is half of it."""
    if pred.dim() == 1:
        return (pred - lam2).abs()
    return (pred - lam2[:, None]).abs().mean(dim=-1)


def l2_loss(pred: torch.Tensor, lam2: torch.Tensor) -> torch.Tensor:
    """The paper's L2 = 1/(2|V|) sum_i (y_i - lambda_2)^2, averaged over graphs."""
    if pred.dim() == 1:
        return 0.5 * ((pred - lam2) ** 2).mean()
    return 0.5 * ((pred - lam2[:, None]) ** 2).mean()
