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


@pytest.mark.slow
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


@pytest.mark.slow
def test_the_speed_axis_scores_tracking_per_round_and_resumes(tmp_path: Path) -> None:
    """Random waypoint teams at rest and at 0.2 units/s: at rest every estimator sees one
    graph (the flood exact, the classical one close after 64 rounds); moving, the flood still
    tracks within a few percent while the others fall behind; two kinds of row per cell."""
    from trainer.sweep import SPEED_ESTIMATORS

    cfg = _cfg(tmp_path, axis="speed", values=(0.0, 0.2), count=4, size=8)
    rows = sweep(cfg)
    assert len(rows) == 2 * len(SPEED_ESTIMATORS) * 2
    assert (tmp_path / "sweep-speed.png").stat().st_size > 10_000
    err = {(float(r["value"]), r["estimator"], r["kind"]): float(r["median_rel"]) for r in rows}
    rounds = {(float(r["value"]), r["kind"]): int(r["robots"]) for r in rows}
    assert rounds[(0.0, "connected")] == 4 * (64 - 16) and rounds[(0.0, "disconnected")] == 0
    assert err[(0.0, "flood", "connected")] == 0.0 and err[(0.0, "classical", "connected")] < 0.05
    assert 0.0 < err[(0.2, "flood", "connected")] < 0.2  # it lags its D + 1 rounds
    for name in ("classical", "general", "general-T4", "local-T8"):
        assert err[(0.2, name, "connected")] > err[(0.2, "flood", "connected")], name
    mtime = (tmp_path / "sweep-speed.csv").stat().st_mtime_ns
    assert len(sweep(cfg)) == len(rows)  # resumed
    assert (tmp_path / "sweep-speed.csv").stat().st_mtime_ns == mtime


def test_held_values_and_tracking_errors_follow_the_summarys_rules() -> None:
    import numpy as np

    from trainer.sweep import held_values, tracking_errors

    est = np.array([[1.0, np.nan], [2.0, 5.0], [3.0, 6.0], [4.0, 7.0]])
    # a window of 2: only rounds 1 and 3 are answers, held through the next window
    held = held_values(est, 2)
    assert np.isnan(held[0]).all() and held[1].tolist() == held[2].tolist() == [2.0, 5.0]
    assert held_values(est, None)[0, 1] != held_values(est, None)[0, 1]  # NaN: nothing yet
    assert held_values(est, None)[1].tolist() == [2.0, 5.0]
    rel, abs_on, dark = tracking_errors(held, np.array([1.0, 7.0, 0.0, 5.5]), warmup=1)
    assert rel == [0.5, 0.0] and abs_on == [3.5, 0.0] and dark == [3.5]


def test_the_other_axes_options_record_is_unchanged_by_the_speed_options() -> None:
    """A sweep resumes only with the options it was made with (its JSON beside the CSV):
    the speed axis's own options are left out of every other axis's record."""
    import json

    from trainer.sweep import _options

    made = json.loads((ROOT / "docs" / "sweeps" / "rgg10" / "sweep-drop.json").read_text())
    cfg = SweepConfig(axis="drop", count=100)
    assert json.loads(json.dumps(_options(cfg))) == made
