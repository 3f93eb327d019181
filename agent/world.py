"""A moving team's world, numpy only: the motion options, each robot's path, and the graph
at every round (its links, the links gained and lost, the true lambda_2).

Time advances with the rounds: round r happens at t = r x period, the robots are where their
paths (agent/motion.py) put them at that time, and the graph of round r is the unit disk of
those positions (agent/radio.py: the pairs closer than the range). Links change only between
rounds. `MotionOptions` declares the motion flags once (agent/config.py `opt`): the
``orchestrator motion`` preview takes them, and a moving ``orchestrator run`` can. `timeline`
gives rounds 0..N-1 of a team's paths (the same options, seed, team and period give the same
timeline); `graphs_of` the same from positions however they came (robots that report where
they are).
"""

from __future__ import annotations

import math
from collections.abc import Collection, Sequence
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np

from agent.config import DURATION, FLOAT, PATH, VECTOR, check_duration, opt
from agent.graphs import geometric_links, lambda2
from agent.motion import Arena, MotionError, positions, rigid_paths, waypoint_paths
from agent.motion import Path as RobotPath
from agent.radio import LossCurve, link_lengths, link_weight
from agent.trajectory import read_trajectory

MODELS = ("waypoint", "rigid", "trajectory")
Link = tuple[str, str]


@dataclass(frozen=True)
class MotionOptions:
    """How the robots move (agent/motion.py has the models' definitions)."""

    motion: str | None = opt(
        None,
        "how the robots move: waypoint (random waypoint in an arena: --speed, --pause-s, "
        "--arena), rigid (the formation translates at --velocity and turns at --turn-rate "
        "about its centroid) or trajectory (interpolated from --trajectory FILE)",
        choices=MODELS, group="motion",
    )  # fmt: skip
    speed: float = opt(
        0.05, "waypoint: the robots' speed, position units per second", FLOAT,
        group="motion", metavar="V",
    )  # fmt: skip
    pause_s: float = opt(
        1.0, "waypoint: the wait at each waypoint, in seconds", DURATION, group="motion",
        metavar="S",
    )  # fmt: skip
    arena: tuple[float, ...] | None = opt(
        None, "waypoint: the box waypoints are drawn in, low corner then high corner (6 "
        "numbers in 3D)", VECTOR, group="motion", metavar="X0,Y0,X1,Y1",
        shown="the bounding box of the start positions",
    )  # fmt: skip
    velocity: tuple[float, ...] = opt(
        (0.0, 0.0), "rigid: the formation's velocity, position units per second (VX,VY or "
        "VX,VY,VZ)", VECTOR, group="motion", metavar="VX,VY", shown="0,0",
    )  # fmt: skip
    turn_rate: float = opt(
        0.0, "rigid: the turn rate about the centroid, rad/s, counterclockwise seen from +z",
        FLOAT, group="motion", metavar="RAD_S",
    )  # fmt: skip
    trajectory: Path | None = opt(
        None, "trajectory: a CSV file with a header t,robot,x,y (or t,robot,x,y,z), t in "
        "seconds, interpolated linearly", PATH, group="motion", metavar="FILE",
    )  # fmt: skip

    #: the options each model reads (a given option another model reads is an error)
    USES = {
        "waypoint": ("speed", "pause_s", "arena"),
        "rigid": ("velocity", "turn_rate"),
        "trajectory": ("trajectory",),
    }

    def validate(self, given: Collection[str] = ()) -> MotionOptions:
        """Check the values and that every option in ``given`` (the flags a user gave) is
        one the model reads; MotionError, one line naming the flag."""
        if self.motion is None:
            stray = [n for n in given if n != "motion"]
            if stray:
                raise MotionError(f"--{stray[0].replace('_', '-')} needs a --motion")
            return self
        if self.motion not in MODELS:
            raise MotionError(f"--motion must be one of {MODELS}, not {self.motion!r}")
        uses = self.USES[self.motion]
        for name in given:
            if name != "motion" and name not in uses:
                owner = next(m for m, names in self.USES.items() if name in names)
                raise MotionError(f"--{name.replace('_', '-')} is for --motion {owner}")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise MotionError(f"--speed must be a finite number > 0, not {self.speed!r}")
        check_duration("pause_s", self.pause_s)
        if not math.isfinite(self.turn_rate):
            raise MotionError(f"--turn-rate must be a finite number, not {self.turn_rate!r}")
        if self.arena is not None:
            Arena.of(self.arena)
        if self.motion == "trajectory" and self.trajectory is None:
            raise MotionError("--motion trajectory needs --trajectory FILE")
        return self

    def paths(self, ids: Sequence[str], starts: np.ndarray, seed: int = 0) -> list[RobotPath]:
        """Every robot's path (in the order of ``ids``) from its start [n, d]."""
        if self.motion == "waypoint":
            arena = None if self.arena is None else Arena.of(self.arena)
            return list(waypoint_paths(ids, starts, arena, self.speed, self.pause_s, seed))
        if self.motion == "rigid":
            return list(rigid_paths(starts, self.velocity, self.turn_rate))
        if self.motion == "trajectory" and self.trajectory is not None:
            return list(read_trajectory(self.trajectory, ids))
        raise MotionError("no --motion given")

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


@dataclass(frozen=True)
class Timeline:
    """The graph of every round of a moving team (module docstring)."""

    ids: tuple[str, ...]
    period_s: float
    positions: np.ndarray  # [rounds, n, d]
    links: tuple[tuple[Link, ...], ...]  # per round, in robot order
    gained: tuple[tuple[Link, ...], ...]  # per round: links not in the round before (none at 0)
    lost: tuple[tuple[Link, ...], ...]  # per round: links of the round before gone
    lambda2: np.ndarray  # [rounds]: the true lambda_2, 0 when disconnected
    drop: np.ndarray | None = None  # [rounds]: the mean drop probability of the links
    #: a team that acts (agent/acting.py): the links weighted by agent/radio.py
    #: `link_weight` under this range (``lambda2`` and `adjacency` are then the weighted
    #: graph's: what its robots estimate); None: unweighted
    weighted_range: float | None = None

    @property
    def rounds(self) -> int:
        return len(self.links)

    def time(self, r: int) -> float:
        return r * self.period_s

    @property
    def changes(self) -> int:
        """Links gained plus links lost, over every round."""
        return sum(len(g) + len(lo) for g, lo in zip(self.gained, self.lost, strict=True))

    @property
    def disconnected(self) -> int:
        """The rounds whose graph is disconnected (lambda_2 = 0)."""
        return int(np.count_nonzero(self.lambda2 == 0.0))

    def adjacency(self, r: int) -> np.ndarray:
        """[n, n] float: round r's links as an adjacency matrix (robots in ``ids`` order),
        weighted when the team acts (``weighted_range``)."""
        if self.weighted_range is not None:
            return weighted_adjacency(self.positions[r], self.weighted_range)
        index = {rid: k for k, rid in enumerate(self.ids)}
        adj = np.zeros((len(self.ids), len(self.ids)))
        for a, b in self.links[r]:
            adj[index[a], index[b]] = adj[index[b], index[a]] = 1.0
        return adj


def weighted_adjacency(pos: np.ndarray, radius: float) -> np.ndarray:
    """[n, n]: w(d_ij) of robots at ``pos`` [n, d] (agent/radio.py `link_weight`), 0 on the
    diagonal and beyond the range."""
    w = link_weight(link_lengths(pos), radius)
    np.fill_diagonal(w, 0.0)
    return np.asarray(w)


def round_links(ids: Sequence[str], adj: np.ndarray) -> tuple[Link, ...]:
    """The links of adjacency ``adj`` [n, n], ``(a, b)`` with a before b in ``ids``, in robot
    order."""
    rows, cols = np.nonzero(np.triu(adj, 1))
    return tuple((ids[i], ids[j]) for i, j in zip(rows.tolist(), cols.tolist(), strict=True))


def timeline(
    paths: Sequence[RobotPath], ids: Sequence[str], radius: float, period_s: float,
    rounds: int, loss: LossCurve | None = None,
) -> Timeline:  # fmt: skip
    """Rounds 0..``rounds`` - 1 of the team on ``paths``: positions at t = r x ``period_s``,
    then `graphs_of` them."""
    if not (math.isfinite(period_s) and period_s > 0):
        raise MotionError(f"the period must be a finite number > 0, not {period_s!r}")
    if rounds < 1:
        raise MotionError(f"the rounds must be at least 1, not {rounds}")
    pos = np.stack([positions(paths, r * period_s) for r in range(rounds)])
    return graphs_of(ids, pos, radius, period_s, loss)


def graphs_of(
    ids: Sequence[str], pos: np.ndarray, radius: float, period_s: float,
    loss: LossCurve | None = None, weighted: bool = False,
) -> Timeline:  # fmt: skip
    """The timeline of positions [rounds, n, d] however they came (a motion model, or the
    positions robots report): each round's links under ``radius``, their changes and the
    true lambda_2 (agent/graphs.py; ``weighted``: of the weighted graph, a team that acts),
    and with ``loss`` the links' mean drop probability."""
    index = {rid: k for k, rid in enumerate(ids)}
    links, gained, lost, lam, drop = [], [], [], [], []
    before: set[Link] = set()
    for r in range(len(pos)):
        adj = geometric_links(pos[r], radius)
        now = round_links(ids, adj)
        here = set(now)
        gained.append(tuple(lk for lk in now if lk not in before) if r else ())
        lost.append(tuple(sorted(before - here, key=lambda lk: (index[lk[0]], index[lk[1]]))))
        links.append(now)
        before = here
        lam.append(lambda2(weighted_adjacency(pos[r], radius) if weighted else adj))
        if loss is not None:
            lengths = link_lengths(pos[r])
            ps = [float(loss.drop(lengths[index[a], index[b]], radius)) for a, b in now]
            drop.append(float(np.mean(ps)) if ps else 0.0)
    return Timeline(
        ids=tuple(ids), period_s=period_s, positions=np.asarray(pos), links=tuple(links),
        gained=tuple(gained), lost=tuple(lost), lambda2=np.array(lam),
        drop=np.array(drop) if loss is not None else None,
        weighted_range=radius if weighted else None,
    )  # fmt: skip
