"""Training: a tiny run lowers the loss; a resumed run equals a straight one exactly."""

from __future__ import annotations

import csv
import dataclasses
from pathlib import Path

import numpy as np
import pytest

from agent.weights import load_weights
from trainer.train import TrainConfig, train


def tiny(tmp: Path, runs: str, epochs: int) -> TrainConfig:
    return dataclasses.replace(
        TrainConfig(),
        steps=2,
        hidden_size=16,
        epochs=epochs,
        batch_size=32,
        train_count=400,
        val_count=120,
        threads=1,
        progress=False,
        runs_dir=str(tmp / runs),
        cache_dir=str(tmp / "cache"),
    )


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """A straight 3-epoch run, and a 2-epoch run then resumed to 3 epochs."""
    tmp = tmp_path_factory.mktemp("train")
    straight = train(tiny(tmp, "straight", 3))
    train(tiny(tmp, "resumed", 2))
    resumed = train(tiny(tmp, "resumed", 3))
    return {"straight": straight, "resumed": resumed}


def _history(path: Path) -> list[dict]:
    return load_weights(path).provenance["history"]


def test_tiny_training_lowers_the_loss(runs) -> None:
    hist = _history(runs["straight"])
    assert [h["epoch"] for h in hist] == [1, 2, 3]
    assert hist[-1]["train_loss"] < hist[0]["train_loss"]
    assert hist[-1]["val_mae"] < hist[0]["val_mae"]
    for h in hist:
        assert h["val_l1"] == pytest.approx(h["val_mae"] / 2)


def test_metrics_csv_has_one_row_per_epoch(runs) -> None:
    csv_path = runs["straight"].parent / "metrics.csv"
    with open(csv_path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert [int(r["epoch"]) for r in rows] == [1, 2, 3]
    assert {"train_loss", "val_l1", "val_mae", "seconds"} <= set(rows[0])


def test_resumed_run_equals_straight_run_exactly(runs) -> None:
    a, b = load_weights(runs["straight"]), load_weights(runs["resumed"])
    for name in a.tensors:
        np.testing.assert_array_equal(a.tensors[name], b.tensors[name], err_msg=name)
    drop = lambda hist: [{k: v for k, v in h.items() if k != "seconds"} for h in hist]  # noqa: E731
    assert drop(_history(runs["straight"])) == drop(_history(runs["resumed"]))


def test_provenance_records_the_data_generator(runs) -> None:
    prov = load_weights(runs["straight"]).provenance
    assert prov["train_data"]["family"] == "rgg"
    assert prov["train_data"]["radius"] == 0.45
    assert prov["train_data"]["count"] == 400
    assert prov["epochs_trained"] == 3


def test_resume_refuses_another_configuration(tmp_path: Path) -> None:
    train(tiny(tmp_path, "r", 1))
    other = dataclasses.replace(tiny(tmp_path, "r", 2), lr=5e-4)
    with pytest.raises(SystemExit, match="different configuration"):
        train(other)
