"""The PyG peer model equals ours (message bias 0); the training benchmark runs end to end."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest
import torch

from agent.weights import ModelConfig
from trainer.model import GatedGNN
from trainer.pyg_model import PygGNN, dense_to_edge_index

ROOT = Path(__file__).resolve().parents[2]


def test_edge_index_of_a_dense_batch() -> None:
    adj = torch.zeros(2, 3, 3)
    adj[0, 0, 1] = adj[0, 1, 0] = 1
    adj[1, 1, 2] = adj[1, 2, 1] = 1
    pairs = set(map(tuple, dense_to_edge_index(adj).t().tolist()))
    assert pairs == {(1, 0), (0, 1), (5, 4), (4, 5)}


@pytest.mark.parametrize("readout", ["local", "global"])
@pytest.mark.parametrize("spmm", [False, True])
def test_pyg_model_matches_ours_without_message_bias(readout: str, spmm: bool) -> None:
    torch.manual_seed(4)
    model = GatedGNN(ModelConfig(hidden_size=20, steps=3, readout=readout))
    with torch.no_grad():
        model.message_fn.bias.zero_()
    upper = torch.triu((torch.rand(4, 7, 7) < 0.5).float(), 1)
    adj = upper + upper.transpose(1, 2)
    peer = PygGNN.from_model(model, spmm=spmm)
    assert peer.conv.weight.shape == (3, 20, 20)
    assert (
        sum(p.numel() for p in peer.parameters()) == sum(p.numel() for p in model.parameters()) - 20
    )  # tied weight, no message bias
    with torch.no_grad():
        torch.testing.assert_close(peer(adj), model(adj), atol=1e-5, rtol=1e-5)


def test_training_benchmark_runs(tmp_path: Path, capsys, monkeypatch) -> None:
    spec = importlib.util.spec_from_file_location("bench_train", ROOT / "benchmarks/bench_train.py")
    assert spec and spec.loader
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "bench_train", bench)  # dataclasses look the module up
    spec.loader.exec_module(bench)
    argv = ["--epoch-fraction", "0.2", "--train-count", "300", "--cache-dir", str(tmp_path)]
    argv += ["--hidden-size", "8", "--steps", "2", "--gemm-size", "64", "--warmup", "1"]
    argv += ["--variants", "fused", "reference", "pyg", "pyg-spmm", "--bf16", "--profile"]
    assert bench.main(argv) == 0
    out = capsys.readouterr().out
    for v in ("fused", "reference", "pyg", "pyg-spmm"):
        assert f"\n{v} " in out
    assert "bf16" in out and "GFLOP/s" in out and "equivalence" in out
    shares = re.findall(r"^  (.+?) +([0-9.]+)%  +[0-9.]+ s/epoch$", out, re.M)
    assert [name for name, _ in shares][0] == "GEMM (mm, addmm)" and len(shares) == 5
    assert sum(float(pct) for _, pct in shares) == pytest.approx(100, abs=0.5)
    assert float(shares[0][1]) > 0
