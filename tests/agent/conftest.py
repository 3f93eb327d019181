"""Fixtures for agent tests: weights exported by the trainer, a team of agents, a router."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from agent_harness import Router, Team, free_ports


@pytest.fixture(scope="session")
def make_weights(tmp_path_factory: pytest.TempPathFactory) -> Callable[..., Path]:
    """``make_weights(steps, readout="local", seed=0)``: a weights file exported by the trainer."""
    import torch

    from agent.weights import ModelConfig
    from trainer.export import export_model
    from trainer.model import GatedGNN

    root = tmp_path_factory.mktemp("weights")
    cache: dict[tuple[int, str, int], Path] = {}

    def make(steps: int, readout: str = "local", seed: int = 0) -> Path:
        key = (steps, readout, seed)
        if key not in cache:
            torch.manual_seed(seed)
            model = GatedGNN(ModelConfig(steps=steps, readout=readout))
            cache[key] = export_model(model, root / f"{readout}-T{steps}-s{seed}.l2w")
        return cache[key]

    return make


@pytest.fixture
def team(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[Team]:
    run_id = "t" + "".join(c if c.isalnum() else "-" for c in request.node.name)[:40]
    t = Team(tmp_path, run_id)
    try:
        yield t
    finally:
        t.kill_all()


@pytest.fixture
def router(team: Team) -> Iterator[Router]:
    r = Router(team.run_id, free_ports(1)[0])
    try:
        yield r
    finally:
        r.close()
