"""Fixtures for orchestrator tests: trainer-exported weights and the `team` fixture."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from summary_check import check_summaries

from orchestrator.testing import orchestrator_options, team  # noqa: F401  (registers them)

REPO = Path(__file__).resolve().parents[2]
CHILDREN = Path(__file__).resolve().parent / "children"
WAIT_S = 90.0  # generous: a training job may be using both cores


def cli(*args: str, cwd: Path = REPO, timeout: float = WAIT_S) -> subprocess.CompletedProcess[str]:
    """``python -m orchestrator ARGS`` run to its end, output captured."""
    return subprocess.run(
        [sys.executable, "-m", "orchestrator", *args],
        cwd=cwd,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def weights4(make_weights: Callable[..., Path]) -> Path:
    return make_weights(4)


@pytest.fixture
def orchestrator_options(weights4: Path) -> dict[str, Any]:  # noqa: F811 - overrides the default
    """Every team of these tests: local T=4 test weights, generous ready deadline, and the
    T model rounds alone (agreement rounds: tests/orchestrator/test_orch_agreement.py)."""
    return {"weights": weights4, "ready_timeout_s": WAIT_S, "agree_rounds": 0}


def child_command(name: str, *args: str) -> list[str]:
    """Command line of one of the small misbehaving programs in tests/orchestrator/children."""
    return [sys.executable, str(CHILDREN / f"{name}.py"), *args]


@pytest.fixture(autouse=True)
def _summaries_match_the_schema(tmp_path: Path) -> Iterator[None]:
    """After every test: each summary.json its runs wrote validates against the published
    schema and reads back through `load_summary` to the same bytes (summary_check.py)."""
    yield
    check_summaries(tmp_path)
