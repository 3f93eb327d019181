"""Fixtures shared by every test package: weights files exported by the trainer."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def make_weights(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``make_weights(steps, readout="local", seed=0, pool="mean")``: a trainer-exported file.

    Randomly initialised (seeded) models: tests never depend on the shipped weights.
    """
    import torch

    from agent.weights import ModelConfig
    from trainer.export import export_model
    from trainer.model import GatedGNN

    root = tmp_path_factory.mktemp("weights")
    cache: dict[tuple[int, str, int, str], Path] = {}

    def make(steps: int, readout: str = "local", seed: int = 0, pool: str = "mean") -> Path:
        key = (steps, readout, seed, pool)
        if key not in cache:
            torch.manual_seed(seed)
            model = GatedGNN(ModelConfig(steps=steps, readout=readout, global_pool=pool))
            cache[key] = export_model(model, root / f"{readout}-T{steps}-s{seed}-{pool}.l2w")
        return cache[key]

    return make
