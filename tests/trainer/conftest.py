"""Fixtures for trainer tests: tiny weights files and a tidy torch thread count."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from agent.weights import ModelConfig
from trainer.export import export_model
from trainer.model import GatedGNN

NAMES = [f"{r}-T{t}" for r in ("local", "global") for t in (2, 4, 8)]


def fake_history(steps: int, readout: str, epochs: int = 4) -> list[dict[str, float]]:
    base = 0.2 / steps + (0.02 if readout == "local" else 0.0)
    return [
        {
            "epoch": e,
            "train_loss": base / e,
            "val_l1": base / e,
            "val_mae": 2 * base / e,
            "seconds": 1.0,
        }
        for e in range(1, epochs + 1)
    ]


@pytest.fixture(scope="session")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A directory with the six model files (hidden size 8, random weights, fake histories)."""
    root = tmp_path_factory.mktemp("tiny-weights")
    for name in NAMES:
        readout, steps = name.split("-T")
        torch.manual_seed(int(steps))
        cfg = ModelConfig(hidden_size=8, readout_hidden=8, steps=int(steps), readout=readout)
        prov = {"history": fake_history(int(steps), readout)}
        export_model(GatedGNN(cfg), root / f"{name}.l2w", prov)
    return root


@pytest.fixture(autouse=True)
def _one_thread() -> Iterator[None]:
    """One torch thread per test (tiny tensors; and train() sets it anyway), then restore.

    Two OpenMP threads on a machine whose cores are busy can be 10-50x slower.
    """
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)
