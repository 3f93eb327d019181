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


class _Interrupt(Exception):
    """Stands in for Ctrl-C or a killed job in the middle of an epoch."""


@pytest.fixture(scope="module")
def runs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """Straight 3-epoch runs, one interrupted in epoch 3 and rerun, one raised from 2 to 3."""
    import trainer.train as tt

    tmp = tmp_path_factory.mktemp("train")
    straight = train(tiny(tmp, "straight", 3))
    real_epoch = tt.train_epoch

    def dies_in_epoch_3(model, opt, data, cfg, epoch, desc):  # type: ignore[no-untyped-def]
        if epoch == 2:
            raise _Interrupt
        return real_epoch(model, opt, data, cfg, epoch, desc)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(tt, "train_epoch", dies_in_epoch_3)
        with pytest.raises(_Interrupt):
            train(tiny(tmp, "resumed", 3))
    resumed = train(tiny(tmp, "resumed", 3))
    # raising --epochs on resume: equal to a straight run when the rate does not depend on
    # the budget (the default decay spans all epochs, so it does; 0 = constant does not)
    const = lambda name, e: dataclasses.replace(tiny(tmp, name, e), decay_epochs=0)  # noqa: E731
    straight_const = train(const("straight-const", 3))
    train(const("raised", 2))
    raised = train(const("raised", 3))
    return {
        "straight": straight,
        "resumed": resumed,
        "straight_const": straight_const,
        "raised": raised,
    }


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


def _assert_same_run(a_path: Path, b_path: Path) -> None:
    a, b = load_weights(a_path), load_weights(b_path)
    for name in a.tensors:
        np.testing.assert_array_equal(a.tensors[name], b.tensors[name], err_msg=name)
    drop = lambda hist: [{k: v for k, v in h.items() if k != "seconds"} for h in hist]  # noqa: E731
    assert drop(_history(a_path)) == drop(_history(b_path))


def test_interrupted_run_resumed_equals_straight_run_exactly(runs) -> None:
    assert [h["epoch"] for h in _history(runs["resumed"])] == [1, 2, 3]
    _assert_same_run(runs["straight"], runs["resumed"])


def test_run_raised_on_resume_equals_straight_run_at_a_constant_rate(runs) -> None:
    _assert_same_run(runs["straight_const"], runs["raised"])


def test_learning_rate_schedules() -> None:
    from trainer.train import epoch_lr

    cfg = dataclasses.replace(TrainConfig(), epochs=4, lr=1.0)
    assert cfg.decay_epochs == -1  # default: linear decay over every epoch
    assert [epoch_lr(cfg, e) for e in range(4)] == pytest.approx([4 / 5, 3 / 5, 2 / 5, 1 / 5])
    const = dataclasses.replace(cfg, decay_epochs=0)
    assert [epoch_lr(const, e) for e in range(4)] == [1.0] * 4
    last2 = dataclasses.replace(cfg, decay_epochs=2)
    assert [epoch_lr(last2, e) for e in range(4)] == pytest.approx([1, 1, 2 / 3, 1 / 3])


def test_bad_decay_epochs_is_refused(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="--decay-epochs -2"):
        train(dataclasses.replace(tiny(tmp_path, "bad", 1), decay_epochs=-2))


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


def test_export_only_writes_the_checkpoint_as_it_is(runs, tmp_path: Path) -> None:
    """`--export-only --out F` (what ships a model from a run still going): the weights of
    the checkpoint, its history, no training, whatever the epoch budget."""
    tmp = runs["straight"].parents[2]
    cfg = dataclasses.replace(
        tiny(tmp, "straight", 50), export_only=True, out=str(tmp_path / "now.l2w")
    )
    path = train(cfg)
    _assert_same_run(runs["straight"], path)
    with pytest.raises(SystemExit, match="no checkpoint"):
        train(dataclasses.replace(tiny(tmp_path, "none", 1), export_only=True))


def test_init_starts_from_another_files_message_and_gru(runs, tmp_path: Path) -> None:
    """--init: a fine-tune starts from the given file's message function and GRU (the readout
    starts fresh); a file of another shape is refused."""
    base = load_weights(runs["straight"])
    out = train(dataclasses.replace(tiny(tmp_path, "ft", 0), init=str(runs["straight"]), seed=7))
    w = load_weights(out)
    for name in ("message.weight", "message.bias", "gru.weight_ih", "gru.bias_hh"):
        np.testing.assert_array_equal(w.tensors[name], base.tensors[name])
    assert not np.array_equal(w.tensors["readout.out.weight"], base.tensors["readout.out.weight"])
    bigger = dataclasses.replace(
        tiny(tmp_path, "ft2", 0), hidden_size=8, init=str(runs["straight"])
    )
    with pytest.raises(SystemExit, match="does not match"):
        train(bigger)
