"""pytest support: the ``team`` fixture gives a test real teams and leaves no process behind.

    # conftest.py
    from orchestrator.testing import orchestrator_options, team  # noqa: F401  (registers them)

    @pytest.fixture
    def orchestrator_options(my_weights):        # optional: defaults for every team
        return {"weights": my_weights}

    # test_faults.py
    def test_survives_a_kill(team):
        summary = team("topologies/ring10.json").kill(3, at_round=2).run()
        assert summary.robot(3)["status"] == "killed" and summary.status == "ok"

``team(topology, **options)`` takes a path or a `Topology` and returns a `Team` whose runs go
under the test's tmp_path. After the test every run is stopped (SIGINT, SIGTERM, SIGKILL)
and the test fails if any process it started is still alive.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TypeVar

import pytest

from orchestrator.procstate import is_alive
from orchestrator.team import Team
from orchestrator.topology import Topology

T = TypeVar("T")


def poll_for(
    condition: Callable[[], T], timeout: float = 30.0, interval: float = 0.01, what: str = ""
) -> T:
    """Wait until ``condition()`` is truthy (returning it), or fail after ``timeout`` s."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"timed out after {timeout} s waiting for {what or condition}")
        time.sleep(interval)


class TeamFactory:
    """Makes teams for one test and, on `close`, guarantees their processes are gone."""

    def __init__(self, runs_dir: Path, **defaults: Any) -> None:
        self.runs_dir = runs_dir
        self.defaults = defaults
        self.teams: list[Team] = []

    def __call__(self, topology: Topology | str | Path, **options: Any) -> Team:
        opts = {"runs_dir": self.runs_dir, **self.defaults, **options}
        if isinstance(topology, Topology):
            made = Team(topology, **opts)
        else:
            made = Team.from_file(topology, **opts)
        self.teams.append(made)
        return made

    def pids(self) -> list[tuple[int, int | None]]:
        """(pid, start ticks) of every process the teams started."""
        return [
            (c.pid, c.start_ticks)
            for t in self.teams
            for run in t.runs
            for c in run.sup.children.values()
        ]

    def close(self) -> list[int]:
        """Stop every run; returns the PIDs that were still alive afterwards (then SIGKILLed)."""
        for t in self.teams:
            for run in t.runs:
                run.finish()
        left = [pid for pid, ticks in self.pids() if is_alive(pid, ticks)]
        for t in self.teams:
            for run in t.runs:
                run.sup.kill_all_now()
        return left


@pytest.fixture
def orchestrator_options() -> dict[str, Any]:
    """Default `RunOptions` fields for every team of a test; override it in a conftest.py."""
    return {}


@pytest.fixture
def team(tmp_path: Path, orchestrator_options: dict[str, Any]) -> Iterator[TeamFactory]:
    """A team factory; every process it started is gone when the test ends."""
    factory = TeamFactory(tmp_path / "runs", **orchestrator_options)
    try:
        yield factory
    finally:
        left = factory.close()
    assert not left, f"agent processes outlived the test: {left}"
