"""The Python library: build a team, add faults, run it, get the summary.

    from orchestrator import Team
    summary = Team.from_file("topologies/ring10.json").kill(3, at_round=2).run()
    summary.status, summary.lost, summary.robot(0)["estimate"]

    with Team.from_file(path).period(50).start() as run:   # the live run (runner.TeamRun)
        run.wait_ready(); run.start()
        ...                                   # e.g. publish on run.control.session
        summary = run.wait()

Each fault method returns the team, so calls chain; the vocabulary is orchestrator/faults.py.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from orchestrator.faults import (
    EVERY,
    Delay,
    Drop,
    Fault,
    Kill,
    Partition,
    Scenario,
    Stall,
    load_scenario,
)
from orchestrator.formats import load_topology
from orchestrator.options import RunOptions
from orchestrator.plan import Plan, make_plan
from orchestrator.runner import TeamRun
from orchestrator.summary import Summary
from orchestrator.topology import Topology


class Team:
    """A topology, run options and a list of faults; `run` spawns it for real."""

    def __init__(self, topology: Topology, **options: Any) -> None:
        self.topology = topology
        self.options = RunOptions(**options)
        self.faults: list[Fault] = []
        self.runs: list[TeamRun] = []  # every run started, for the pytest fixture

    @classmethod
    def from_file(cls, path: str | Path, max_robots: int | None = None, **options: Any) -> Team:
        """Load (and validate) a topology file; raises TopologyError naming the file.
        ``max_robots`` raises the robot limit (orchestrator/formats.py MAX_ROBOTS)."""
        limit = {} if max_robots is None else {"max_robots": max_robots}
        return cls(load_topology(path, **limit), **options)

    # -- options --------------------------------------------------------------------------
    def configure(self, **options: Any) -> Team:
        """Change run options (fields of orchestrator.options.RunOptions)."""
        self.options = dataclasses.replace(self.options, **options)
        return self

    def period(self, ms: float) -> Team:
        """Rounds at a fixed period (a robot's control loop rate); 0 = as fast as possible."""
        return self.configure(period_ms=float(ms))

    def weights(self, path: str | Path) -> Team:
        return self.configure(weights=Path(path))

    # -- faults ---------------------------------------------------------------------------
    def add(self, *faults: Fault) -> Team:
        self.faults.extend(faults)
        return self

    def scenario(self, source: str | Path | Scenario) -> Team:
        """Add a scenario file's faults (and its period, if it sets one)."""
        sc = source if isinstance(source, Scenario) else load_scenario(source)
        if sc.period_ms is not None:
            self.period(sc.period_ms)
        return self.add(*sc.faults)

    def kill(
        self, robot: str | int, at_round: int | None = None, at_time: float | None = None
    ) -> Team:
        """SIGKILL ``robot`` at the start of round ``at_round`` or ``at_time`` s after start."""
        return self.add(Kill(str(robot), at_round, at_time))

    def stall(
        self,
        robot: str | int,
        ms: float,
        at_round: int | None = None,
        at_time: float | None = None,
    ) -> Team:
        """SIGSTOP ``robot`` at a round or time, SIGCONT ``ms`` later."""
        return self.add(Stall(str(robot), float(ms), at_round, at_time))

    def delay(
        self,
        robot: str | int,
        ms: float,
        jitter: float = 0.0,
        from_round: int = 0,
        until_round: int | None = None,
    ) -> Team:
        """Delay ``robot``'s outgoing states by ``ms`` (+- ``jitter``) in rounds [from, until)."""
        return self.add(Delay(str(robot), float(ms), float(jitter), from_round, until_round))

    def drop(
        self,
        p: float,
        robot: str | int | None = None,
        link: tuple[str | int, str | int] | None = None,
        from_round: int = 0,
        until_round: int | None = None,
    ) -> Team:
        """Drop states with probability ``p``: ``robot``'s inputs ("*": everyone's) or a link."""
        if robot is None and link is None:
            robot = EVERY
        ends = None if link is None else (str(link[0]), str(link[1]))
        rid = None if robot is None else str(robot)
        return self.add(Drop(float(p), rid, ends, from_round, until_round))

    def partition(
        self,
        groups: Iterable[Iterable[str | int]],
        from_round: int = 0,
        until_round: int | None = None,
    ) -> Team:
        """Cut the team into ``groups`` (robots left out form one more group) from a round."""
        gs = tuple(tuple(str(r) for r in g) for g in groups)
        return self.add(Partition(gs, from_round, until_round))

    # -- running --------------------------------------------------------------------------
    def plan(self) -> Plan:
        """Check everything and freeze what would happen (orchestrator/plan.py): the loaded
        weights, the fault schedule (`plan.lines`: one line per fault, with its mechanism)
        and every agent's configuration. Raises a one-line error; spawns nothing."""
        return make_plan(self.topology, self.faults, self.options)

    def start(self) -> TeamRun:
        """A live run, launched (agents spawning); use it as a context manager."""
        run = TeamRun(self.plan())
        self.runs.append(run)
        try:
            run.launch()
        except BaseException:
            run.finish()
            raise
        return run

    def run(self, picture: bool | None = None) -> Summary:
        """Run the team to the end and return the summary (also in runs/<id>/summary.json)."""
        run = TeamRun(self.plan())
        self.runs.append(run)
        return run.run(picture=picture)
