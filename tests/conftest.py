"""Fixtures shared by every test package: weights files exported by the trainer."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def make_weights(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``make_weights(steps, readout="local", seed=0, pool="mean", **config)``: a
    trainer-exported file; ``config``: other ModelConfig fields (features, aggregation, ...).

    Randomly initialised (seeded) models: tests never depend on the shipped weights.
    """
    import torch

    from agent.weights import ModelConfig
    from trainer.export import export_model
    from trainer.model import GatedGNN

    root = tmp_path_factory.mktemp("weights")
    cache: dict[tuple[object, ...], Path] = {}

    def make(
        steps: int, readout: str = "local", seed: int = 0, pool: str = "mean", **config: object
    ) -> Path:
        key = (steps, readout, seed, pool, *sorted(config.items()))
        if key not in cache:
            torch.manual_seed(seed)
            cfg = ModelConfig(steps=steps, readout=readout, global_pool=pool, **config)  # type: ignore[arg-type]
            extra = f"-c{len(cache)}" if config else ""  # a file per distinct config
            name = f"{readout}-T{steps}-s{seed}-{pool}{extra}.l2w"
            cache[key] = export_model(GatedGNN(cfg), root / name)
        return cache[key]

    return make


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Tests marked ``scale`` (hundreds of robots, minutes) run only with GNNL2_SCALE_TESTS=1:
    they stay out of the default suite."""
    import os

    if os.environ.get("GNNL2_SCALE_TESTS") == "1":
        return
    skip = pytest.mark.skip(reason="a scale test: set GNNL2_SCALE_TESTS=1 to run it")
    for item in items:
        if "scale" in item.keywords:
            item.add_marker(skip)
