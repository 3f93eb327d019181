"""Fixtures for agent tests: weights exported by the trainer, a team of agents, a router."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from agent_harness import AgentHarness, Router, free_ports


@pytest.fixture
def team(tmp_path: Path, request: pytest.FixtureRequest) -> Iterator[AgentHarness]:
    run_id = "t" + "".join(c if c.isalnum() else "-" for c in request.node.name)[:40]
    t = AgentHarness(tmp_path, run_id)
    try:
        yield t
    finally:
        t.kill_all()


@pytest.fixture
def router(team: AgentHarness) -> Iterator[Router]:
    r = Router(team.run_id, free_ports(1)[0])
    try:
        yield r
    finally:
        r.close()
