"""``orchestrator run MISSION --controller KIND``: a team that acts, planned and scored.

A mission file (agent/mission.py: each robot's start and goal, the range, the speed limit)
is the team: its topology is the robots at their starts under the range. Every robot moves
itself (agent/acting.py), so nothing about the world is planned ahead: each robot dials the
whole team (the plan's dialling graph is complete) and learns from the positions in each
round's messages who is in range. The world is computed afterwards from the positions the
robots logged (`world`: agent/world.py `graphs_of`, weighted by agent/radio.py
`link_weight`: the truth the robots estimate), and the summary's ``timeline`` and
``tracking`` score it as a moving run's; ``mission`` adds connectivity, goals and paths
(agent/closed_loop.py `mission_metrics`). What a team that acts does not take is refused
here, one line.
"""

from __future__ import annotations

import json
import warnings
from collections import Counter
from collections.abc import Mapping
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from agent import mission as mission_file
from agent.closed_loop import mission_metrics
from agent.config import ACTING_ESTIMATORS, AgentConfig
from agent.control import ControlParams
from agent.mission import Mission
from agent.world import Timeline, graphs_of
from orchestrator.options import AUTO, RunOptions
from orchestrator.topology import Robot, Topology, TopologyWarning

#: a robot is at its goal within this distance (agent/control.py's default)
GOAL_TOLERANCE = ControlParams().goal_tolerance
#: the most robots of a team that acts: every robot dials every other (a full mesh)
MAX_ACTING_ROBOTS = 100


def is_mission(path: str | Path) -> bool:
    """Whether ``path`` is a mission file (a JSON object whose ``format`` is a mission's),
    not a topology file; anything unreadable is left to the topology reader's errors."""
    p = Path(path)
    try:
        if not p.is_file() or p.stat().st_size > mission_file.MAX_BYTES:
            return False
        data = json.loads(p.read_text(encoding="utf-8-sig"))
    except (OSError, ValueError, RecursionError):  # too deep: the topology reader says so
        return False
    return isinstance(data, dict) and data.get("format") == mission_file.FORMAT


def validate_line(path: str | Path) -> str:
    """``orchestrator validate``'s line for a mission file: ``ok ...`` or the problem."""
    try:
        m = mission_file.load(path)
    except mission_file.MissionError as exc:
        return str(exc)
    return (
        f"ok {path}: mission {m.name}, {len(m)} robots, range {m.radius:g}, speed {m.speed:g}; "
        f"lambda_2 at the start {topology(m, str(path)).lambda2():.4f}"
    )


def describe(plan: Any) -> list[str]:
    """The ``--dry-run`` line of a team that acts (none for any other)."""
    if plan.mission is None:
        return []
    m = plan.mission
    return [
        f"acting ({plan.options.controller} controller): {plan.steps} rounds of "
        f"{plan.options.period_ms:g} ms, {len(m)} robots from their starts to their goals "
        f"(range {m.radius:g}, speed limit {m.speed:g}); each robot dials the whole team; the "
        "topology above is the team at its starts"
    ]


def topology(mission: Mission, source: str = "<memory>") -> Topology:
    """The team at its starts under the mission's range."""
    robots = [
        Robot(rid, tuple(map(float, p))) for rid, p in zip(mission.ids, mission.starts, strict=True)
    ]
    with warnings.catch_warnings():  # a mission file checks its own start (agent/mission.py)
        warnings.simplefilter("ignore", TopologyWarning)
        return Topology.from_range(robots, mission.radius, name=mission.name, source=source)


def complete(topo: Topology) -> Topology:
    """The dialling graph: every pair of robots (each robot hears the whole team)."""
    ids = topo.ids
    pairs = tuple((a, b) for i, a in enumerate(ids) for b in ids[i + 1 :])
    return replace(topo, links=pairs)


def options(given: RunOptions, mission: Mission | None, moves: bool = False) -> RunOptions:
    """The run options of a team that acts, checked (one-line ValueError): the estimator
    defaults to the flood (a GNN is refused: no Fiedler vector), a period and rounds or a
    duration are needed, and --motion, --hosts, --netns and --by-hand are not taken."""
    if given.controller is None:
        if mission is not None:
            raise ValueError(
                f"mission {mission.name} is a team that acts: give --controller goal or "
                "connectivity (docs/acting.md)"
            )
        return given
    if mission is None:
        raise ValueError("--controller needs a mission file as TEAM (orchestrator mission)")
    if moves:
        raise ValueError("--controller and --motion: a team acts or is moved, not both")
    if len(mission.ids) > MAX_ACTING_ROBOTS:
        raise ValueError(
            f"{mission.name}: a team that acts is at most {MAX_ACTING_ROBOTS} robots (each "
            f"dials every other), not {len(mission.ids)}"
        )
    out = given
    if given.estimator == "gnn":
        if str(given.weights) != str(AUTO):
            raise ValueError(
                f"a team that acts runs --estimator {' or '.join(ACTING_ESTIMATORS)} (its "
                "controller needs a Fiedler vector): drop --weights"
            )
        out = replace(given, estimator="flood")
    if not out.period_ms > 0:
        raise ValueError("--controller needs --period-ms P > 0: round r happens at t = r x P")
    if out.controller == "learned":  # the policy file, checked once (agent/policy.py)
        from agent.policy import load_policy
        from agent.weights import WeightsError

        try:
            load_policy(out.policy)
        except (WeightsError, OSError, ValueError) as exc:
            raise ValueError(f"--policy: {exc}") from None
    if out.rounds is None and out.duration_s is None:
        raise ValueError("--controller needs --rounds N or --duration-s S")
    refused = {"--hosts": out.hosts is not None, "--netns": out.netns,
               "--by-hand": bool(out.by_hand)}  # fmt: skip
    for what, on in refused.items():
        if on:
            raise ValueError(f"a team that acts does not take {what} (docs/acting.md)")
    return out


def agents(
    configs: dict[str, AgentConfig],
    mission: Mission,
    controller: str,
    rounds: int,
    policy: Path | None = None,
) -> dict[str, AgentConfig]:
    """Every robot's configuration: its start, goal, the range, the speed limit, the
    controller and the rounds (its --neighbors are the whole team: `complete`)."""
    out = {}
    for k, rid in enumerate(mission.ids):
        out[rid] = replace(
            configs[rid], controller=controller, rounds=rounds, agree_rounds=0,
            start=tuple(map(float, mission.starts[k])), goal=tuple(map(float, mission.goals[k])),
            range=float(mission.radius), speed_max=float(mission.speed),
            policy=str(Path(policy).resolve()) if controller == "learned" and policy else None,
        ).validate()  # fmt: skip
    return out


def positions(ids: tuple[str, ...], rows: dict[str, list[Any]], rounds: int) -> np.ndarray:
    """[rounds, n, d]: each robot's logged position per round (``rows[rid][r]``, None when
    it logged no round r: it keeps its last position, a killed robot where it died)."""
    first = next(p for rid in ids for p in rows.get(rid, []) if p is not None)
    out = np.zeros((rounds, len(ids), len(first)))
    for k, rid in enumerate(ids):
        seq = rows.get(rid, [])
        last = next((p for p in seq if p is not None), first)
        for r in range(rounds):
            p = seq[r] if r < len(seq) and seq[r] is not None else last
            out[r, k] = last = p
    return out


def world(mission: Mission, pos: np.ndarray, period_s: float) -> Timeline:
    """The team's weighted graph of every round, from the positions the robots logged."""
    return graphs_of(mission.ids, pos, mission.radius, period_s, weighted=True)


def final_topology(plan: Any, stats: Mapping[str, Any]) -> Topology:
    """The team at the positions of its last round logged (a killed robot where it died),
    weighted: what the summary scores the robots' last estimates against."""
    topo = plan.topology
    robots = []
    for r in topo.robots:
        logged = stats[r.id].positions if r.id in stats else {}
        pos = logged[max(logged)] if logged else r.pos
        robots.append(Robot(r.id, tuple(map(float, pos))))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", TopologyWarning)
        moved = Topology.from_range(robots, topo.range, name=topo.name, source=topo.source)
    return replace(moved, weighted=True)


def mission_info(
    plan: Any, tl: Timeline, stats: Mapping[str, Any], gone_from: Mapping[str, int]
) -> Any:
    """The summary's ``mission`` (orchestrator/results/summary.py `MissionInfo`)."""
    from orchestrator.results import summary as sm
    from orchestrator.results.tracking import truths

    mission = plan.mission
    alive = np.array(
        [[gone_from.get(rid, tl.rounds) > r for rid in tl.ids] for r in range(tl.rounds)]
    )
    m = mission_metrics(
        tl.positions, mission.goals, mission.radius, tl.period_s, GOAL_TOLERANCE, alive
    )
    modes: Counter[str] = Counter(v for st in stats.values() for v in st.modes.values())
    return sm.MissionInfo(
        name=mission.name, source=plan.topology.source, controller=plan.options.controller,
        robots=len(mission.ids), range=float(mission.radius), speed=float(mission.speed),
        tolerance=GOAL_TOLERANCE, connected=float(m.connected_fraction),
        longest_disconnected=int(m.longest_disconnected), min_lambda2=float(m.min_lambda2),
        min_weighted_lambda2=float(np.min(truths(tl, gone_from))) if tl.rounds else 0.0,
        goal_time_s=m.goal_time, reached=float(m.reached_fraction),
        path_mean=float(m.mean_path), path_max=float(m.max_path),
        modes=dict(sorted(modes.items())),
    )  # fmt: skip
