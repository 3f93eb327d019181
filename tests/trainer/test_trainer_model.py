"""The torch model: shapes, locality, permutation invariance, and fused path == step loop."""

from __future__ import annotations

import dataclasses
import itertools

import pytest
import torch

from agent.weights import ModelConfig
from trainer.model import GatedGNN, l2_loss


def random_adj(b: int, n: int, p: float = 0.4, seed: int = 0, dtype=torch.float32) -> torch.Tensor:
    g = torch.Generator().manual_seed(seed)
    upper = torch.triu((torch.rand(b, n, n, generator=g) < p).to(dtype), 1)
    return upper + upper.transpose(1, 2)


@pytest.mark.parametrize("readout", ["local", "global"])
def test_output_shapes(readout: str) -> None:
    model = GatedGNN(ModelConfig(hidden_size=16, steps=2, readout=readout))
    out = model(random_adj(5, 7))
    assert out.shape == ((5, 7) if readout == "local" else (5,))


def test_initial_state_is_local() -> None:
    model = GatedGNN(ModelConfig(hidden_size=8))
    h = model.initial_state(torch.tensor([[2.0, 0.0, 3.0]]))
    expected = torch.tensor([[1, 2, 0, 0, 0, 0, 0, 0], [1, 0, 0, 0, 0, 0, 0, 0], [1, 3] + [0] * 6])
    assert torch.equal(h[0], expected.float())


@pytest.mark.parametrize("pool", ["mean", "readout_mean"])
def test_global_readout_is_permutation_invariant(pool: str) -> None:
    torch.manual_seed(1)
    model = GatedGNN(ModelConfig(hidden_size=32, steps=4, readout="global", global_pool=pool))
    adj = random_adj(6, 9, seed=2)
    perm = torch.randperm(9)
    permuted = adj[:, perm][:, :, perm]
    with torch.no_grad():
        torch.testing.assert_close(model(permuted), model(adj), atol=1e-5, rtol=1e-5)


def test_local_readout_is_permutation_equivariant() -> None:
    torch.manual_seed(1)
    model = GatedGNN(ModelConfig(hidden_size=32, steps=4))
    adj = random_adj(6, 9, seed=3)
    perm = torch.randperm(9)
    with torch.no_grad():
        out, out_p = model(adj), model(adj[:, perm][:, :, perm])
    torch.testing.assert_close(out_p, out[:, perm], atol=1e-5, rtol=1e-5)


def test_parameter_names_are_the_checkpoint_format() -> None:
    keys = set(GatedGNN(ModelConfig()).state_dict())
    assert keys == {
        "message_fn.weight",
        "message_fn.bias",
        "gru.weight_ih",
        "gru.weight_hh",
        "gru.bias_ih",
        "gru.bias_hh",
        "readout_hidden.weight",
        "readout_hidden.bias",
        "readout_out.weight",
        "readout_out.bias",
    }


def _run(model: GatedGNN, adj: torch.Tensor, y: torch.Tensor, fused: bool):
    model.fused = fused
    model.zero_grad()
    pred = model(adj)
    l2_loss(pred, y).backward()
    return pred.detach(), {k: p.grad.clone() for k, p in model.named_parameters()}


CASES = list(
    itertools.product(
        ["local", "global"], [1, 2, 4, 8], [1, 3, 11], [(("one", "degree")), ("degree",)]
    )
)


@pytest.mark.parametrize("readout,steps,n,features", CASES)
def test_fused_path_equals_step_loop(readout: str, steps: int, n: int, features) -> None:
    """Same outputs and gradients: exactly (1e-12) in float64, to 1e-5 in float32."""
    for dtype, tol in ((torch.float64, 1e-12), (torch.float32, 1e-5)):
        torch.manual_seed(steps * 31 + n)
        cfg = ModelConfig(hidden_size=24, steps=steps, readout=readout, features=features)
        model = GatedGNN(cfg).to(dtype)
        with torch.no_grad():
            for p in model.parameters():
                p.mul_(1.5)  # livelier gates than the default init
        adj = random_adj(5, n, seed=n, dtype=dtype)
        y = torch.rand(5, dtype=dtype)
        ref_out, ref_grad = _run(model, adj, y, fused=False)
        out, grad = _run(model, adj, y, fused=True)
        torch.testing.assert_close(out, ref_out, atol=tol, rtol=tol)
        for k in ref_grad:
            scale = float(ref_grad[k].abs().max()) + 1e-30
            err = float((grad[k] - ref_grad[k]).abs().max()) / scale
            assert err < tol * 10, f"{dtype} grad {k}: relative error {err:.2e}"


def test_fused_path_at_paper_size() -> None:
    """Hidden 100, T=8, a batch of 10-node graphs: float32 outputs within 1e-5."""
    torch.manual_seed(0)
    model = GatedGNN(ModelConfig())
    adj = random_adj(64, 10, p=0.45, seed=5)
    y = torch.rand(64)
    ref_out, ref_grad = _run(model, adj, y, fused=False)
    out, grad = _run(model, adj, y, fused=True)
    torch.testing.assert_close(out, ref_out, atol=1e-5, rtol=1e-5)
    for k in ref_grad:
        torch.testing.assert_close(grad[k], ref_grad[k], atol=1e-6, rtol=1e-4)


def test_fused_path_is_skipped_under_bf16_autocast() -> None:
    model = GatedGNN(ModelConfig(hidden_size=16, steps=2))
    with torch.autocast("cpu", dtype=torch.bfloat16):
        assert model(random_adj(2, 5)).dtype == torch.bfloat16


def test_forward_takes_the_fused_path(monkeypatch: pytest.MonkeyPatch) -> None:
    import trainer.model

    calls = []
    real = trainer.model.fused_propagate

    def counting(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    monkeypatch.setattr(trainer.model, "fused_propagate", counting)
    model = GatedGNN(ModelConfig(hidden_size=16, steps=2))
    model(random_adj(2, 5))
    assert calls == [1]
    model.fused = False
    model(random_adj(2, 5))
    assert calls == [1]


def test_the_two_global_pools_differ_as_documented() -> None:
    """mean: MLP(mean_v h_v); readout_mean: mean_v MLP(h_v) (the local estimates, averaged)."""
    torch.manual_seed(4)
    cfg = ModelConfig(hidden_size=16, steps=3, readout="global")
    mean_model = GatedGNN(cfg)
    per_robot = GatedGNN(dataclasses.replace(cfg, global_pool="readout_mean"))
    per_robot.load_state_dict(mean_model.state_dict())
    adj = random_adj(4, 6, seed=5)
    with torch.no_grad():
        h = mean_model.propagate(adj)
        torch.testing.assert_close(mean_model(adj), mean_model._mlp(h.mean(dim=1)))
        torch.testing.assert_close(per_robot(adj), mean_model._mlp(h).mean(dim=1))
        assert not torch.allclose(mean_model(adj), per_robot(adj))


def test_unknown_global_pool_is_refused() -> None:
    with pytest.raises(ValueError, match="global_pool must be one of"):
        ModelConfig(readout="global", global_pool="max")
