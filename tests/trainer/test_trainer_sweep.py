"""`python -m trainer sweep` (issue 13): a tiny grid gives its CSV and figure, resumes, and its
batch numbers equal real teams' (benchmarks/sweep_real.py: drops and a kill, real processes)."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import pytest

from trainer.sweep import SweepConfig, sweep

ROOT = Path(__file__).resolve().parents[2]


def _cfg(tmp_path: Path, **kw) -> SweepConfig:
    base = {"count": 3, "size": 6, "constant": 1.0, "out": str(tmp_path), "progress": False}
    base.update(kw)
    return SweepConfig(**base)


def test_a_tiny_drop_sweep_writes_its_csv_and_figure_and_resumes(tmp_path: Path, capsys) -> None:
    cfg = _cfg(tmp_path, axis="drop", values=(0.0, 0.3), classical_rounds=40)
    rows = sweep(cfg)
    path = tmp_path / "sweep-drop.csv"
    with open(path, newline="") as f:
        on_disk = list(csv.DictReader(f))
    # learned, T8, classical, flood (local and agreed each), constant (local only)
    assert len(on_disk) == len(rows) == 2 * (2 + 2 + 2 + 2 + 1)
    assert (tmp_path / "sweep-drop.png").stat().st_size > 10_000
    clean = {r["estimator"]: float(r["median_rel"]) for r in on_disk if r["value"] == "0.0"}
    noisy = {r["estimator"]: float(r["median_rel"]) for r in on_disk if r["value"] == "0.3"}
    assert noisy["classical"] > clean["classical"]  # the drops are real
    assert clean["classical"] < 1e-3  # 40 rounds are plenty for 6 robots
    assert clean["flood"] < 1e-9 and noisy["flood"] < 1e-9  # exact: drops cost rounds only
    mtime = path.stat().st_mtime_ns
    again = sweep(cfg)  # resumed: every cell is there, nothing is recomputed
    assert len(again) == len(rows) and path.stat().st_mtime_ns == mtime
    with pytest.raises(ValueError, match="other options"):
        sweep(_cfg(tmp_path, axis="drop", values=(0.0, 0.3), classical_rounds=41))


def test_the_rounds_axis_runs_each_learned_model_at_its_own_t(tmp_path: Path) -> None:
    rows = sweep(_cfg(tmp_path, axis="rounds", rounds_grid=(4, 64)))
    rounds = {(r["estimator"], int(r["rounds"])) for r in rows}
    assert {("classical", 4), ("classical", 64), ("local-T2", 2), ("local-T8", 8)} <= rounds
    assert {("general-T2", 2), ("general-T4", 4), ("general-T8", 8), ("general", 16)} <= rounds
    err = {
        (r["estimator"], int(r["rounds"])): r["median_rel"] for r in rows if r["kind"] == "local"
    }
    assert err[("classical", 64)] < err[("classical", 4)]
    assert err[("flood", 32)] < 1e-9 < err[("flood", 1)]  # exact once it has crossed the team


def test_the_constant_comes_without_a_training_set_cache(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys
) -> None:
    """The general model's constant is stored (no 100,000-graph set is drawn or cached); a
    training set not listed is sampled in memory; what is cached goes to the one cache
    folder, its size printed."""
    import dataclasses

    import numpy as np
    import torch

    from agent.weights import ModelConfig
    from trainer import data, sizes
    from trainer.export import export_model
    from trainer.model import GatedGNN
    from trainer.sweep import training_constant

    monkeypatch.setattr(data, "CACHE_DIR", tmp_path / "cache")
    drawn: list[int] = []
    real_generate = data.generate
    monkeypatch.setattr(data, "generate", lambda spec, *a: drawn.append(spec.count) or
                        real_generate(spec, *a))  # fmt: skip
    assert training_constant(SweepConfig()) == sizes.TRAINING_MEDIANS["89953d527546aafb"]
    assert drawn == [] and not (tmp_path / "cache").exists()
    # a training set of its own (5,000 graphs of 4-5 robots): a 2,000-graph sample
    spec = data.GraphSpec(sizes=(4, 5), count=5_000, seed=3)
    cfg = ModelConfig(hidden_size=8, readout_hidden=8, steps=2, readout="local")
    torch.manual_seed(0)
    w = tmp_path / "own.l2w"
    export_model(GatedGNN(cfg), w, {"train_data": dataclasses.asdict(spec)})
    median = sizes.training_median(w)
    assert drawn == [sizes.MEDIAN_SAMPLE] and not (tmp_path / "cache").exists()
    sample = real_generate(dataclasses.replace(spec, count=sizes.MEDIAN_SAMPLE))
    assert median == float(np.median(sample.all_labels()))
    # cached (by `trainer data` or a training run): in CACHE_DIR, with its size on stderr
    small = dataclasses.replace(spec, count=50)
    data.load_or_generate(small)
    path = data.cache_file(small)
    assert path.parent == tmp_path / "cache" and path.exists()
    assert f"({path.stat().st_size / 1e6:.1f} MB)" in capsys.readouterr().err


def test_real_teams_equal_the_batch_form_under_drops_and_a_kill(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    spec = importlib.util.spec_from_file_location("sweep_real", ROOT / "benchmarks/sweep_real.py")
    assert spec and spec.loader
    bench = importlib.util.module_from_spec(spec)
    monkeypatch.setitem(sys.modules, "sweep_real", bench)
    spec.loader.exec_module(bench)
    for axis, value in (("drop", 0.2), ("kill", 0.2)):
        cfg = _cfg(tmp_path / axis, axis=axis, values=(value,), classical_rounds=30)
        worst, compared = bench.check_real(cfg, 1, runs_dir=tmp_path / "runs")
        assert compared >= 10 and worst <= 1e-9, (axis, compared, worst)
