"""trainer/policy.py: a tiny imitation run, the export round trip, torch against numpy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from agent.control import Controller, Sense
from agent.policy import LearnedController, PolicyConfig, features, load_policy
from trainer.policy import (
    PolicyGNN,
    PolicyTrainConfig,
    Recorder,
    batch,
    concat,
    evaluate_mse,
    export_policy,
    model_from_policy,
    rollout,
    train_policy,
)

R, V = 2.5, 0.25


def random_sense(rng: np.random.Generator) -> Sense:
    """A robot with an estimate > 0 and 0-6 neighbours within range, some without a Fiedler
    component."""
    p = rng.normal(size=2)
    nbrs = {}
    for j in range(int(rng.integers(0, 7))):
        q = p + rng.uniform(0.05, R * 0.99) * np.array([1.0, 0.0]) @ _rot(rng.uniform(0, 6.3))
        nbrs[str(j)] = (q, None if rng.random() < 0.15 else float(rng.normal(0, 0.3)))
    return Sense(
        position=p, goal=p + rng.normal(0, 2.0, size=2), estimate=float(rng.uniform(0.01, 1.0)),
        fiedler=None if rng.random() < 0.1 else float(rng.normal(0, 0.3)), neighbors=nbrs,
    )  # fmt: skip


def _rot(a: float) -> np.ndarray:
    return np.array([[np.cos(a), np.sin(a)], [-np.sin(a), np.cos(a)]])


def test_torch_and_numpy_give_the_same_velocities() -> None:
    torch.manual_seed(3)
    model = PolicyGNN(PolicyConfig(hidden=16)).double()
    ctrl = LearnedController(model.policy(), R, V)
    rng = np.random.default_rng(0)
    senses = [random_sense(rng) for _ in range(40)]
    rec = Recorder(Controller("connectivity", R, V), None, R, V)
    for s in senses:
        rec.velocity(s)
    data = rec.data(np.float64)
    with torch.no_grad():
        y = model(*batch(data, np.arange(len(senses)))[:3]).numpy()
    for s, yi in zip(senses, y, strict=True):
        rot = features(s, R, V, ctrl.params)[2]
        assert np.allclose(V * rot.T @ yi, ctrl.velocity(s), rtol=0, atol=1e-12)
    assert np.abs(y).max() > 1e-3  # not a trivially zero network
    assert sum(len(s.neighbors) == 0 for s in senses) > 0


def test_recorded_labels_are_the_teacher_in_the_frame() -> None:
    rng = np.random.default_rng(1)
    teacher = Controller("connectivity", R, V)
    rec = Recorder(teacher, None, R, V)
    s = random_sense(rng)
    u = rec.velocity(s)
    rot = features(s, R, V, teacher.params)[2]
    assert np.allclose(rot.T @ rec.y[0] * V, u)
    rec.velocity(Sense(position=s.position, goal=s.goal, estimate=None, fiedler=None))
    assert len(rec.x) == 1  # no estimate: not a network state, not recorded


def test_export_then_load_round_trips(tmp_path: Path) -> None:
    torch.manual_seed(0)
    model = PolicyGNN(PolicyConfig(hidden=8))
    path = export_policy(model, path=tmp_path / "p.l2w", samples=[3])
    loaded = load_policy(path)
    assert loaded.config == model.config and loaded.provenance["samples_per_phase"] == [3]
    again = model_from_policy(loaded)
    for name, t in model.export_tensors().items():
        assert torch.equal(again.export_tensors()[name], t)


def test_a_tiny_training_run_learns_and_resumes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.chdir(tmp_path)
    cfg = PolicyTrainConfig(out=str(tmp_path / "p.l2w"), name="tiny", kinds=("march",), sizes=(4,),
                            seeds=(7,), hidden=16, epochs=3, dagger=1, dagger_epochs=1, jobs=1,
                            lr=5e-3)  # fmt: skip
    train_policy(cfg)
    hist = load_policy(cfg.out).provenance["history"]
    assert [h["phase"] for h in hist] == [0, 0, 0, 1]
    assert hist[2]["train_mse"] < hist[0]["train_mse"]
    assert (tmp_path / "runs/tiny/data-1.npz").exists()
    (tmp_path / "runs/tiny/data-0.npz").unlink()
    train_policy(cfg)  # everything done: resumes at the end, rolls nothing out again
    assert not (tmp_path / "runs/tiny/data-0.npz").exists()
    assert load_policy(cfg.out).provenance["history"] == hist
    with pytest.raises(ValueError, match="other options"):
        train_policy(PolicyTrainConfig(**{**cfg.__dict__, "hidden": 8}))


def test_rollout_data_is_consistent() -> None:
    data = rollout(("march", 4, 7, 0.2, None))
    assert len(data["x"]) == len(data["y"]) == len(data["count"]) > 100
    assert data["count"].sum() == len(data["e"])
    both = concat([data, data])
    assert np.array_equal(both["e"][both["start"][-1] :], data["e"][data["start"][-1] :])
    model = PolicyGNN(PolicyConfig(hidden=8))
    assert evaluate_mse(model, both, np.arange(10)) >= 0.0


def test_the_cli_lists_every_option(capsys: pytest.CaptureFixture[str]) -> None:
    from trainer.__main__ import main

    with pytest.raises(SystemExit) as e:
        main(["policy", "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert all(f"--{f}" in out for f in ("out", "dagger", "dagger-epochs", "seeds", "jobs"))
