"""`python -m trainer head`: a hop readout fitted on a trained model's frozen GRU."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest
import torch

from agent.model import NumpyGNN
from agent.weights import load_weights
from trainer.data import GraphSpec, generate
from trainer.export import model_from_weights
from trainer.head import HeadConfig, train_head
from trainer.train import TrainConfig, train


@pytest.mark.slow
def test_the_head_keeps_the_gru_learns_a_hop_readout_and_exports_a_runnable_file(
    tmp_path: Path,
) -> None:
    cfg = dataclasses.replace(
        TrainConfig(), steps=3, hidden_size=16, epochs=1, batch_size=32, train_count=300,
        val_count=100, threads=1, progress=False, family="mix", size_range=(4, 12),
        degree=(0.0, 6.0), aspect=4.0, output="log", aggregation="mean",
        features=("one", "degree", "log_size"), runs_dir=str(tmp_path / "runs"),
        cache_dir=str(tmp_path / "cache"),
    )  # fmt: skip
    base = train(cfg)
    out = tmp_path / "hops.l2w"
    head = HeadConfig(out=str(out), train_count=300, epochs=3, batch=64, hidden=12,
                      threads=1, cache_dir=cfg.cache_dir)  # fmt: skip
    train_head(base, head)
    w, b = load_weights(out), load_weights(base)
    assert w.config.readout_inputs == ("hops",) and w.config.readout_hidden == 12
    assert w.config.team_readout
    for name in ("message.weight", "gru.weight_ih", "gru.bias_hh"):
        np.testing.assert_array_equal(w.tensors[name], b.tensors[name])  # frozen
    assert w.envelope == b.envelope and w.provenance["head"]["base"] == str(base)
    for key in ("history", "team_history"):
        hist = w.provenance["head"][key]
        assert len(hist) == 3 and hist[-1]["train_loss"] < hist[0]["train_loss"], key
    # the folded standardisation: the torch model of the file equals the numpy agent's
    gs = generate(GraphSpec("mix", (9,), 20, seed=5, degree=(0.0, 6.0), aspect=4.0))
    adj = gs.adj[9]
    with torch.no_grad():
        theirs = model_from_weights(out).estimate(torch.from_numpy(adj).float()).numpy()
    ours = np.stack([NumpyGNN(w).run_graph(a) for a in adj])
    np.testing.assert_allclose(ours, theirs, rtol=1e-5)
    numpy_model = NumpyGNN(w)
    pooled = np.stack(
        [
            numpy_model.agree_value(numpy_model.final_states(a), numpy_model.hop_inputs(a))
            for a in adj
        ]  # fmt: skip
    )
    with torch.no_grad():
        want = model_from_weights(out).agree_values(torch.from_numpy(adj).float()).numpy()
    np.testing.assert_allclose(pooled, want, rtol=1e-5, atol=1e-6)
    assert not np.allclose(pooled, np.log(ours))  # the team readout is another MLP
    # a hop model is a base too (its GRU stays, its readouts are fitted anew), here on the
    # mix and the formations: the file then records that set's envelope
    again = tmp_path / "again.l2w"
    train_head(out, dataclasses.replace(head, out=str(again), family="mixf"))
    w2 = load_weights(again)
    for name in ("message.weight", "gru.weight_ih", "gru.bias_hh"):
        np.testing.assert_array_equal(w2.tensors[name], b.tensors[name])
    assert w2.provenance["head"]["train_data"]["family"] == "mixf"
    assert {"ring", "star"} <= set(w2.envelope["families"]) and "tree" not in w2.envelope[
        "families"
    ]
    # --steps T' < T: the same GRU read after T' rounds; the file runs T' rounds, and the
    # agent's numpy model of it equals its torch model
    short = tmp_path / "short.l2w"
    train_head(base, dataclasses.replace(head, out=str(short), steps=2))
    w3 = load_weights(short)
    assert w3.config.steps == 2 and w3.provenance["head"]["config"]["steps"] == 2
    for name in ("message.weight", "gru.weight_ih", "gru.bias_hh"):
        np.testing.assert_array_equal(w3.tensors[name], b.tensors[name])
    h2 = NumpyGNN(w3).final_states(adj[0])
    b2 = dataclasses.replace(b, config=dataclasses.replace(b.config, steps=2))
    np.testing.assert_allclose(h2, NumpyGNN(b2).final_states(adj[0]), rtol=1e-6)
    assert not np.allclose(h2, NumpyGNN(b).final_states(adj[0]))  # h(2), not h(3)
    with torch.no_grad():
        theirs = model_from_weights(short).estimate(torch.from_numpy(adj).float()).numpy()
    np.testing.assert_allclose(np.stack([NumpyGNN(w3).run_graph(a) for a in adj]), theirs,
                               rtol=1e-5)  # fmt: skip
    with pytest.raises(SystemExit, match="--steps must be 1..3"):
        train_head(base, dataclasses.replace(head, out=str(short), steps=4))
    linear = train(dataclasses.replace(cfg, output="linear", name="linear"))
    with pytest.raises(SystemExit, match="local, log-output base"):
        train_head(linear, head)  # a linear-output model is no base


@pytest.mark.parametrize("steps", [2, 4, 8])
def test_the_shipped_general_gru_read_after_fewer_rounds(steps: int) -> None:
    """weights/general-T<T'>.l2w: the GRU of weights/general.l2w, readouts fitted on h(T')."""
    weights = Path(__file__).resolve().parents[2] / "weights"
    w, g = load_weights(weights / f"general-T{steps}.l2w"), load_weights(weights / "general.l2w")
    assert w.config.steps == steps and w.provenance["head"]["config"]["steps"] == steps
    assert dataclasses.replace(w.config, steps=16) == g.config
    for name in ("message.weight", "gru.weight_ih", "gru.weight_hh", "gru.bias_hh"):
        np.testing.assert_array_equal(w.tensors[name], g.tensors[name])
    assert w.interval is not None  # calibrated (python -m trainer calibrate)
