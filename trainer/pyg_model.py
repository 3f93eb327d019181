"""The same GNN on PyTorch Geometric's ``GatedGraphConv``: the benchmark's peer and a cross-check.

Differences from trainer/model.py, all forced by ``GatedGraphConv``:

* its message is ``x @ W`` with **no bias** (ours is ``W_m h + b_m``), so ``from_model``
  only matches a model whose message bias is zero;
* it has one weight per step, ``weight[T, H, H]``; here a parametrization ties them to one
  [H, H] matrix, as in our model;
* it sums over an edge list (scatter) or a sparse adjacency (``spmm=True``) instead of a
  dense batched matmul, and needs that edge list built from the dense batch each step.

Same GRU cell (gates r, z, n), same zero-padded input features, same readout MLP.
"""

from __future__ import annotations

import warnings

import torch
from torch import nn
from torch.nn.utils import parametrize
from torch_geometric.nn import GatedGraphConv

from agent.weights import ModelConfig
from trainer.model import GatedGNN


class TieSteps(nn.Module):
    """Parametrization: one [H, H] matrix seen as the [T, H, H] weight of GatedGraphConv."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps

    def forward(self, w: torch.Tensor) -> torch.Tensor:
        return w.expand(self.steps, *w.shape)

    def right_inverse(self, w: torch.Tensor) -> torch.Tensor:
        return w[0].clone()


def dense_to_edge_index(adj: torch.Tensor) -> torch.Tensor:
    """[B, n, n] 0/1 adjacency -> edge_index [2, E] (source j, target i) of the disjoint union."""
    b, i, j = adj.nonzero(as_tuple=True)
    n = adj.shape[-1]
    return torch.stack([b * n + j, b * n + i])


class PygGNN(nn.Module):
    """GatedGraphConv (tied weight, no message bias) plus our readout; forward(adj [B, n, n])."""

    def __init__(self, config: ModelConfig, spmm: bool = False) -> None:
        super().__init__()
        self.config = config
        self.spmm = spmm
        h, r = config.hidden_size, config.readout_hidden
        self.conv = GatedGraphConv(h, config.steps, aggr="add")
        parametrize.register_parametrization(self.conv, "weight", TieSteps(config.steps))
        self.readout_hidden = nn.Linear(h, r)
        self.readout_out = nn.Linear(r, 1)

    def forward(self, adj: torch.Tensor) -> torch.Tensor:
        bsz, n, _ = adj.shape
        deg = adj.sum(-1)
        feats = {"one": torch.ones_like(deg), "degree": deg}
        x = torch.stack([feats[f] for f in self.config.features], -1).reshape(bsz * n, -1)
        ei = dense_to_edge_index(adj)
        if self.spmm:
            vals = torch.ones(ei.shape[1], dtype=x.dtype)
            size = (bsz * n, bsz * n)
            with warnings.catch_warnings():  # "sparse CSR support is in beta state"
                warnings.simplefilter("ignore", UserWarning)
                coo = torch.sparse_coo_tensor(ei.flip(0), vals, size, check_invariants=False)
                h = self.conv(x, coo.to_sparse_csr())
        else:
            h = self.conv(x, ei)
        h = h.reshape(bsz, n, -1)
        if self.config.readout == "global":
            h = h.mean(dim=-2)
        return self.readout_out(torch.relu(self.readout_hidden(h))).squeeze(-1)

    @classmethod
    def from_model(cls, model: GatedGNN, spmm: bool = False) -> PygGNN:
        """A PygGNN with ``model``'s weights (its message bias is dropped)."""
        out = cls(model.config, spmm)
        with torch.no_grad():
            out.conv.weight = model.message_fn.weight.t().expand(model.config.steps, -1, -1)
            out.conv.rnn.load_state_dict(model.gru.state_dict())
            out.readout_hidden.load_state_dict(model.readout_hidden.state_dict())
            out.readout_out.load_state_dict(model.readout_out.state_dict())
        return out
