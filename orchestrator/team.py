"""The Python library: build a team, add faults, run it, get the summary.

    from orchestrator import Team
    summary = Team.from_file("topologies/ring10.json").kill(3, at_round=2).run()
    summary.status, summary.lost, summary.robot(0)["estimate"]

    with Team.from_file(path).period(50).start() as run:   # the live run (runner.TeamRun)
        run.wait_ready(); run.start()
        ...                                   # e.g. publish on run.control.session
        summary = run.wait()

Each fault method returns the team, so calls chain; there is one per fault kind, made from
its declaration (orchestrator/faults.py: the keys of the flag and the scenario file, as
keywords; ``help(team.kill)`` lists them).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agent.mission import Mission
from agent.world import MotionOptions
from orchestrator import faults
from orchestrator.faults import Fault, Scenario, load_scenario
from orchestrator.formats import load_topology
from orchestrator.options import RunOptions
from orchestrator.plan import Plan, make_plan
from orchestrator.results.summary import Summary
from orchestrator.runner import TeamRun
from orchestrator.topology import Topology, TopologyError


class Team:
    """A topology, run options and a list of faults; `run` spawns it for real."""

    def __init__(self, topology: Topology, **options: Any) -> None:
        self.topology = topology
        self.options = RunOptions(**options)
        self.faults: list[Fault] = []
        self.motion: MotionOptions | None = None  # a moving team (orchestrator/moving.py)
        self.mission: Mission | None = None  # a team that acts (orchestrator/acting.py)
        self.runs: list[TeamRun] = []  # every run started, for the pytest fixture

    @classmethod
    def from_file(cls, path: str | Path, max_robots: int | None = None, **options: Any) -> Team:
        """Load (and validate) a topology file; raises TopologyError naming the file.
        ``max_robots`` raises the robot limit (orchestrator/formats.py MAX_ROBOTS)."""
        limit = {} if max_robots is None else {"max_robots": max_robots}
        from agent.mission import MissionError, load
        from orchestrator import acting

        if acting.is_mission(path):  # a team that acts (orchestrator/acting.py)
            try:
                mission = load(path)
            except MissionError as exc:
                raise TopologyError(str(exc)) from None
            team = cls(acting.topology(mission, str(path)), **options)
            team.mission = mission
            return team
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

    def move(self, spec: MotionOptions | None = None, **fields: Any) -> Team:
        """Move the team (agent/world.py `MotionOptions`, or its fields as keywords:
        ``team.move(motion="trajectory", trajectory=path)``); needs a period."""
        if spec is None:
            spec = dataclasses.replace(MotionOptions(), **fields).validate(fields)
        self.motion = spec
        return self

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

    def fault(self, kind: str, *args: Any, **kwargs: Any) -> Team:
        """Add a fault of ``kind`` (a registered kind, orchestrator/faults.py KINDS) from its
        keys: positional in the kind's field order, or by keyword. Checked as a flag is
        (FaultError, one line)."""
        return self.add(faults.from_api(kind, args, kwargs))

    def __getattr__(self, name: str) -> Callable[..., Team]:
        """One method per fault kind, named by its ``api`` (``kill``, ``drop``,
        ``link_down``, ...): ``team.kill(3, at_round=2)``, ``team.drop(0.2)``."""
        cls = faults.by_api(name)
        if cls is None:
            raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

        def method(*args: Any, **kwargs: Any) -> Team:
            return self.fault(cls.kind, *args, **kwargs)

        method.__name__ = name
        method.__doc__ = faults.api_doc(cls)
        return method

    def __dir__(self) -> list[str]:
        return sorted(set(super().__dir__()) | {c.api for c in faults.KINDS.values()})

    # -- running --------------------------------------------------------------------------
    def plan(self) -> Plan:
        """Check everything and freeze what would happen (orchestrator/plan.py): the loaded
        weights, the fault schedule (`plan.lines`: one line per fault, with its mechanism)
        and every agent's configuration. Raises a one-line error; spawns nothing."""
        return make_plan(self.topology, self.faults, self.options, self.motion, self.mission)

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
