"""The weights the project ships: every file loads, says what it is, and still estimates well.

Run through the agent's numpy model (what a team runs), on fresh random geometric graphs
drawn with a fixed seed (so the numbers are the same every run), not the validation set the
files were selected on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.model import NumpyGNN
from agent.weights import load_weights
from trainer.data import GraphSpec, generate

WEIGHTS = Path(__file__).resolve().parents[1] / "weights"
NAMES = [f"{r}-T{t}" for r in ("local", "global") for t in (2, 4, 8)]


@pytest.fixture(scope="module")
def fresh() -> list[tuple[np.ndarray, float]]:
    gs = generate(GraphSpec(count=300, seed=20261213))
    return [(a, float(lam)) for n in gs.adj for a, lam in zip(gs.adj[n], gs.lam2[n], strict=True)]


def _fresh_mae(name: str, graphs: list[tuple[np.ndarray, float]]) -> float:
    """Mean absolute error of a shipped model, run by the agent's numpy model, over graphs."""
    model = NumpyGNN(load_weights(WEIGHTS / f"{name}.l2w"))
    return float(np.mean([np.abs(model.run_graph(a) - lam).mean() for a, lam in graphs]))


@pytest.mark.parametrize("name", NAMES)
def test_shipped_file_loads_and_matches_its_name(name: str) -> None:
    w = load_weights(WEIGHTS / f"{name}.l2w")
    readout, steps = name.split("-T")
    assert (w.config.readout, w.config.steps, w.config.hidden_size) == (readout, int(steps), 100)
    prov = w.provenance
    assert prov["train_data"]["count"] == 100_000 and prov["train_data"]["family"] == "rgg"
    assert prov["epochs_trained"] == prov["training"]["epochs"] == len(prov["history"])
    # the paper's budget, with the learning rate decayed over all of it (weights/README.md)
    assert prov["epochs_trained"] == 100
    assert prov["training"]["lr"] == 1e-3 and prov["training"]["decay_epochs"] in (-1, 100)


@pytest.mark.parametrize("name", NAMES)
def test_shipped_model_error_on_fresh_graphs_is_near_its_recorded_one(
    name: str, fresh: list[tuple[np.ndarray, float]]
) -> None:
    mae = _fresh_mae(name, fresh)
    recorded = float(load_weights(WEIGHTS / f"{name}.l2w").provenance["val_mae"])
    # 300 fresh graphs against the 10,000 of validation: same distribution, so close
    assert abs(mae - recorded) <= 0.25 * recorded + 0.005, (mae, recorded)
    assert mae < 0.3  # a constant predictor scores about 0.36


def test_default_model_meets_the_target(fresh: list[tuple[np.ndarray, float]]) -> None:
    """Issue 3's target for the local T = 8 model: MAE at most 0.03."""
    mae = _fresh_mae("local-T8", fresh)
    assert mae <= 0.03, mae
