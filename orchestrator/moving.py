"""``orchestrator run TEAM --motion MODEL``: the world of a moving team, planned up front.

The orchestrator is the world: it moves the team as ``--motion`` says (agent/world.py
`timeline`: round r at t = r x ``--period-ms``, the unit disk of the positions then) for
every round the robots will run, and writes the team's links per round to the run's
``links.json`` (agent/schedule.py) before any robot starts. Each robot reads its own
neighbours of every round from it (agent/moving.py) and dials, when its session opens,
every robot it is linked to in some round; the plan's topology is the final round's graph
(the summary's true lambda_2), the timeline is written as ``timeline.csv``
(orchestrator/preview.py). Faults and ``--netns`` are planned on the union graph (every
link of some round, `union_topology`): a fault that names a link or a robot's neighbours
covers every link it ever has, and the network has one link per pair ever linked; a state
on a link that is not in its round's graph is dropped by the receiver's gate (``off_link``)
before any fault sees it. What a moving run does not take is refused here, one line.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from agent.config import MAX_ROUNDS, ROUND_ESTIMATORS, AgentConfig
from agent.schedule import check_windows
from agent.weights import Weights
from agent.world import MotionOptions, Timeline, timeline
from orchestrator.options import RunOptions
from orchestrator.topology import Topology, TopologyError


def check(topology: Topology, options: RunOptions) -> None:
    """What a moving run needs (positions, a range, a period) and does not take (--hosts,
    robots started by hand or elsewhere: they would need the links file where they run; a
    loss curve, which no run applies); one-line ValueError."""
    if topology.range is None or any(r.pos is None for r in topology.robots):
        raise TopologyError(
            f"{topology.source}: --motion needs positions and a 'range' (orchestrator random, "
            "or make SHAPE SIZE --range R)"
        )
    if not options.period_ms > 0:
        raise ValueError("--motion needs --period-ms P > 0: round r happens at t = r x P")
    refused = {
        "--hosts": options.hosts is not None,
        "--by-hand": bool(options.by_hand),
        "a 'loss' curve": topology.loss is not None,
        "robots with an endpoint": any(r.endpoint is not None for r in topology.robots),
    }
    for what, given in refused.items():
        if given:
            raise ValueError(f"--motion does not take {what} (docs/orchestrator.md, Moving runs)")


def world(topology: Topology, motion: MotionOptions, options: RunOptions, rounds: int) -> Timeline:
    """The team's graph in rounds 0..``rounds`` - 1 under ``motion``."""
    assert topology.range is not None
    starts = np.array([r.pos for r in topology.robots], dtype=np.float64)
    seed = options.seed if options.seed is not None else 0
    paths = motion.paths(topology.ids, starts, seed)
    return timeline(paths, topology.ids, topology.range, options.period_ms / 1e3, rounds)


def final_topology(topology: Topology, tl: Timeline) -> Topology:
    """The team with the last round's links (it may be disconnected: lambda_2 is then 0)."""
    return replace(topology, links=tl.links[-1])


def union_topology(topology: Topology, tl: Timeline) -> Topology:
    """The team with every link of some round (in robot order): what the faults and the
    ``--netns`` network are planned on."""
    index = {rid: k for k, rid in enumerate(tl.ids)}
    ever = {lk for links in tl.links for lk in links}
    return replace(topology, links=tuple(sorted(ever, key=lambda x: (index[x[0]], index[x[1]]))))


def moving_agents(
    agents: dict[str, AgentConfig], links_file: str, rounds: int | None
) -> dict[str, AgentConfig]:
    """Every robot's configuration for the moving run (``agents``: made from the union
    topology, so its neighbours are every robot it is ever linked to): it reads its rounds'
    links from ``links_file`` and runs ``rounds`` (a GNN: in windows of T; None: its T)."""
    return {
        rid: replace(cfg, links=links_file, rounds=rounds).validate() for rid, cfg in agents.items()
    }


def validated(options: RunOptions, moves: bool) -> RunOptions:
    """``options.validate()``; a moving GNN's --rounds (its windows) is checked in `steps`;
    --duration-s is for a moving team only."""
    if not moves and options.duration_s is not None:
        raise ValueError("--duration-s is for a moving team: give --motion MODEL")
    if not (moves and options.estimator == "gnn" and options.rounds is not None):
        return options.validate()
    return replace(replace(options, rounds=None).validate(), rounds=options.rounds)


def steps(options: RunOptions, weights: Weights | None, default: int) -> int:
    """The rounds a moving team runs: --duration-s S (S / --period-ms rounds, rounded up; a
    GNN's to a multiple of its T), --rounds (flood, classical: ``default`` without either; a
    GNN: a multiple of its T, run in windows of T, agent/moving.py) or a GNN's T."""
    if options.duration_s is not None:
        n = max(1, math.ceil(options.duration_s * 1e3 / options.period_ms - 1e-9))
        if weights is not None:
            t = int(weights.config.steps)
            n = t * math.ceil(n / t)
            check_windows(n, weights.config)
        if not ROUND_ESTIMATORS.get(options.estimator, 1) <= n <= MAX_ROUNDS:
            raise ValueError(
                f"--duration-s {options.duration_s:g} at --period-ms {options.period_ms:g} is "
                f"{n} rounds: {options.estimator} needs "
                f"{ROUND_ESTIMATORS.get(options.estimator, 1)}..{MAX_ROUNDS}"
            )
        return n
    if weights is None:
        return options.rounds or default
    if options.rounds is None:
        return int(weights.config.steps)
    check_windows(options.rounds, weights.config)
    return options.rounds


def rounds_of(options: RunOptions, weights: Weights | None, default: int) -> tuple[RunOptions, int]:
    """(the options with --duration-s resolved to its rounds: a GNN then runs in windows,
    the rounds: `steps`)."""
    n = steps(options, weights, default)
    return (options if options.duration_s is None else replace(options, rounds=n)), n


def describe(tl: Timeline | None, motion: MotionOptions | None) -> list[str]:
    """The ``--dry-run`` line of a moving run (none for a static one)."""
    if tl is None or motion is None:
        return []
    gained, lost = sum(map(len, tl.gained)), sum(map(len, tl.lost))
    return [
        f"moving ({motion.motion}): {tl.rounds} rounds of {tl.period_s * 1e3:g} ms, "
        f"{tl.changes} link changes ({gained} gained, {lost} lost), {tl.disconnected} rounds "
        "disconnected; the topology above is the last round's graph; links.json and "
        "timeline.csv are written when the run starts"
    ]
