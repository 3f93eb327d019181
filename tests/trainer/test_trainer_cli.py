"""Command line: help of every subcommand, evaluate and figures on tiny weights."""

from __future__ import annotations

import csv
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from trainer.__main__ import main
from trainer.data import generate
from trainer.evaluate import CONSTANT_LAMBDA2, EvalConfig, format_table, size_range
from trainer.train import TrainConfig


def test_module_help_lists_every_subcommand() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "trainer", "--help"],
        capture_output=True,
        text=True,
        timeout=120,
        check=True,
    ).stdout
    for cmd in ("data", "train", "evaluate", "figures", "sizes"):
        assert cmd in out


@pytest.mark.parametrize(
    "cmd,flags",
    [
        ("evaluate", ["--sizes", "--family", "--count-per-size", "--seed", "--csv"]),
        ("figures", ["--weights-dir", "--runs-dir", "--out"]),
        ("train", ["--readout", "--steps", "--bf16", "--output", "--aggregation", "--gate-bias"]),
        ("sizes", ["--sizes", "--family", "--count-per-size", "--degree", "--csv"]),
    ],
)
def test_subcommand_help(cmd: str, flags: list[str], capsys) -> None:
    with pytest.raises(SystemExit) as exc:
        main([cmd, "--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    for flag in flags:
        assert flag in out


def _configs() -> list[type]:
    from trainer.calibrate import CalibrateConfig
    from trainer.data import GraphSpec
    from trainer.figures import FigureConfig
    from trainer.head import HeadConfig
    from trainer.sizes import SizeConfig
    from trainer.sweep import SweepConfig

    return [TrainConfig, EvalConfig, SizeConfig, SweepConfig, HeadConfig, CalibrateConfig,
            FigureConfig, GraphSpec]  # fmt: skip


@pytest.mark.parametrize("cls", _configs(), ids=lambda c: c.__name__)
def test_every_flag_has_its_declared_help(cls: type) -> None:
    """The help of each flag is the field's declaration (trainer.cli.arg metadata), with its
    default: no field goes without one."""
    import argparse
    import dataclasses

    from trainer.cli import add_dataclass_args

    parser = argparse.ArgumentParser()
    add_dataclass_args(parser, cls)
    helps = {a.dest: a.help for a in parser._actions}
    for f in dataclasses.fields(cls):
        assert f.metadata["help"], f.name
        assert helps[f.name] == f"{f.metadata['help']} (default: {f.default!r})"


def test_a_field_without_help_is_refused() -> None:
    import argparse
    import dataclasses

    from trainer.cli import add_dataclass_args, arg

    @dataclasses.dataclass
    class Config:
        fine: int = arg(1, "declared")
        bare: int = 2  # a comment is not a declaration

    with pytest.raises(TypeError, match="Config.bare"):
        add_dataclass_args(argparse.ArgumentParser(), Config)


def test_constant_is_the_mean_of_the_default_validation_labels() -> None:
    labels = generate(TrainConfig().val_spec()).all_labels()
    assert CONSTANT_LAMBDA2 == pytest.approx(float(labels.mean()), abs=1e-12)


def test_size_range() -> None:
    assert size_range((4, 7)) == [4, 5, 6, 7]
    assert size_range((9,)) == [9]
    with pytest.raises(ValueError):
        size_range((7, 4))


def test_evaluate_prints_a_table_and_writes_csv(tiny_weights: Path, tmp_path: Path, capsys) -> None:
    out_csv = tmp_path / "eval.csv"
    files = [str(tiny_weights / "local-T2.l2w"), str(tiny_weights / "global-T4.l2w")]
    args = ["--sizes", "5", "7", "--family", "rgg", "er", "--count-per-size", "20"]
    assert main(["evaluate", *files, *args, "--csv", str(out_csv)]) == 0
    out = capsys.readouterr().out
    assert "constant" in out and "local-T2" in out and "global-T4" in out
    with open(out_csv, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 2 * 3 * 3  # families x sizes x (constant + 2 models)
    for r in rows:
        assert float(r["l1"]) == pytest.approx(float(r["mae"]) / 2, abs=1e-6)
        assert int(r["graphs"]) == 20


def test_evaluate_rejects_a_bad_file(tmp_path: Path, capsys) -> None:
    bad = tmp_path / "bad.l2w"
    bad.write_bytes(b"nope")
    assert main(["evaluate", str(bad), "--sizes", "5", "--count-per-size", "5"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "bad.l2w" in err


def test_table_marks_training_sizes(tiny_weights: Path) -> None:
    from trainer.evaluate import evaluate_files

    rows = evaluate_files(
        [tiny_weights / "local-T8.l2w"], EvalConfig(sizes=(8, 10), count_per_size=10)
    )
    lines = format_table(rows).splitlines()
    assert any(line.startswith("   9*") for line in lines)
    assert any(line.startswith("   8 ") for line in lines)


def _is_png(path: Path) -> bool:
    return path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_figures_from_weights_alone(tiny_weights: Path, tmp_path: Path) -> None:
    out = tmp_path / "fig"
    args = ["--weights-dir", str(tiny_weights), "--runs-dir", str(tmp_path / "none")]
    rc = main(["figures", *args, "--out", str(out), "--count-per-size", "10", "--sizes", "8", "12"])
    assert rc == 0
    for name in ("l1_vs_epoch.png", "l1_vs_size.png", "team8.png"):
        assert _is_png(out / name), name
    with open(out / "l1_vs_size.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == 5 * 3


def test_figures_skip_missing_files_with_a_warning(
    tiny_weights: Path, tmp_path: Path, capsys
) -> None:
    wdir = tmp_path / "w"
    wdir.mkdir()
    for name in ("local-T2", "global-T8"):
        shutil.copy(tiny_weights / f"{name}.l2w", wdir)
    runs = tmp_path / "runs" / "local-T4"
    runs.mkdir(parents=True)
    (runs / "metrics.csv").write_text(
        "epoch,train_loss,val_l1,val_mae,seconds\n1,0.1,0.05,0.1,2.0\n2,0.08,0.04,0.08,2.0\n"
    )
    out = tmp_path / "fig"
    rc = main(
        [
            "figures",
            "--weights-dir",
            str(wdir),
            "--runs-dir",
            str(tmp_path / "runs"),
            "--out",
            str(out),
            "--count-per-size",
            "5",
            "--sizes",
            "9",
            "10",
        ]
    )
    assert rc == 0
    err = capsys.readouterr().err
    assert "local-T8.l2w missing" in err and "metrics.csv" in err
    assert all(line.startswith("warning: ") for line in err.strip().splitlines())
    assert _is_png(out / "l1_vs_epoch.png") and _is_png(out / "l1_vs_size.png")
    assert not (out / "team8.png").exists()  # needs local-T8


def test_example_team_is_connected_with_eight_robots() -> None:
    from trainer.data import algebraic_connectivity
    from trainer.figures import example_team

    adj, pos = example_team(8)
    assert adj.shape == (8, 8) and pos.shape == (8, 2)
    assert float(algebraic_connectivity(adj)) > 1e-9
    d = np.linalg.norm(pos[:, None] - pos[None], axis=-1) + 9 * np.eye(8)
    assert d.min() >= 0.15


def test_the_general_flags_train_and_export_a_log_model_with_its_envelope(
    tmp_path: Path, capsys
) -> None:
    """Every general-model flag path at a tiny budget (the cleanrl habit): mixed data,
    log output, mean aggregation, random inputs, node-budget batches, gate bias, graph
    weighting; the file records the measured envelope, and `sizes` reads it."""
    from agent.weights import load_weights

    out = tmp_path / "g.l2w"
    args = ["train", "--family", "mix", "--size-range", "4", "12", "--degree", "0", "6",
            "--aspect", "2", "--train-count", "80", "--val-count", "20", "--epochs", "1",
            "--steps", "2", "--hidden-size", "8", "--output", "log", "--aggregation", "mean",
            "--features", "one", "degree", "log_degree", "random", "--batch-nodes", "64",
            "--gate-bias", "2", "--graph-weighted", "--size-weight", "inverse",
            "--runs-dir", str(tmp_path / "runs"), "--cache-dir", str(tmp_path / "cache"),
            "--out", str(out), "--no-progress"]  # fmt: skip
    assert main(args) == 0
    w = load_weights(out)
    cfg = w.config
    assert (cfg.output, cfg.aggregation, cfg.random_inputs) == ("log", "mean", 1)
    assert w.envelope is not None and w.envelope["sizes"][0] >= 4
    assert w.envelope["sizes"][1] <= 12 and set(w.envelope["families"]) <= {"rgg", "er", "ws"}
    assert w.provenance["train_data"]["size_weight"] == "inverse"
    assert "median rel" in capsys.readouterr().out
    assert main(["sizes", str(out), "--sizes", "5", "--count-per-size", "4"]) == 0
    table = capsys.readouterr().out
    assert "g/local" in table and "g/agreed" in table and "constant" in table
