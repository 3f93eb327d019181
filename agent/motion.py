"""Motion models, numpy only: where one robot is at time t (a robot can run its own).

Each model is one path per robot, a pure function of time, ``path.at(t)`` -> position [d]
(d = 2 or 3, in the topology file's position units; t in seconds from the start, >= 0).
A robot's path depends only on its own start, its id, the model's parameters and the run
seed, never on the other robots' paths, so the world (the orchestrator) and each robot
compute the same positions without talking (agent/world.py builds a team's paths and its
graph per round):

- `WaypointPath`, random waypoint (Johnson and Maltz 1996; the model Mininet-WiFi, ns-3 and
  CORE call by that name): from its start the robot goes straight at ``speed`` to a
  waypoint drawn uniformly in the `Arena`, waits ``pause_s`` there, and goes to the next.
  Waypoint k's coordinate a is ``low[a] + (high[a] - low[a]) u``, u = agent/inputs.py
  ``uniform("l2gnn-waypoint", seed, robot, k, a)``: a hash, so anyone recomputes it.
- `RigidPath`, a rigid motion of the initial formation: the team translates at ``velocity``
  and turns at ``turn_rate`` (rad/s, counterclockwise about the z axis) about the centroid
  c of the initial positions: p(t) = c + v t + Rot(w t) (p(0) - c). Pairwise distances,
  and so the links, never change while it moves.
- `TrajectoryPath`, given points (a simulator's or an experiment's log: agent/trajectory.py
  reads the CSV): linear interpolation between them in time; before its first time the
  robot is at its first point, after its last at its last.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agent.inputs import uniform

WAYPOINT_TAG = "l2gnn-waypoint"


class MotionError(ValueError):
    """A motion that cannot be used; the message is one line."""


class Path(Protocol):
    """One robot's motion: its position at time ``t`` (seconds, >= 0)."""

    def at(self, t: float) -> np.ndarray: ...


def _check_time(t: float) -> None:
    if not math.isfinite(t) or t < 0:
        raise MotionError(f"time {t!r} must be a finite number >= 0")


@dataclass(frozen=True)
class Arena:
    """An axis-aligned box: corners ``low`` and ``high`` (2 or 3 coordinates each)."""

    low: tuple[float, ...]
    high: tuple[float, ...]

    def __post_init__(self) -> None:
        if len(self.low) != len(self.high) or len(self.low) not in (2, 3):
            raise MotionError("an arena is X0,Y0,X1,Y1 (or X0,Y0,Z0,X1,Y1,Z1 in 3D)")
        for a, (lo, hi) in enumerate(zip(self.low, self.high, strict=True)):
            if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
                raise MotionError(
                    f"the arena's axis {'xyz'[a]} runs from {lo:g} to {hi:g}: it needs a "
                    "finite low corner below the high one"
                )

    @classmethod
    def of(cls, corners: Sequence[float]) -> Arena:
        """From ``X0,Y0,X1,Y1`` (or six numbers in 3D): the low corner, then the high one."""
        if len(corners) not in (4, 6):
            raise MotionError(f"an arena is 4 numbers X0,Y0,X1,Y1 (or 6 in 3D), not {len(corners)}")
        half = len(corners) // 2
        return cls(tuple(map(float, corners[:half])), tuple(map(float, corners[half:])))

    @classmethod
    def around(cls, starts: np.ndarray) -> Arena:
        """The bounding box of the robots' start positions [n, d] (the default arena)."""
        low, high = starts.min(axis=0), starts.max(axis=0)
        flat = [a for a in range(starts.shape[1]) if low[a] == high[a]]
        if flat:
            raise MotionError(
                f"every robot starts at the same {'xyz'[flat[0]]}: the team's bounding box is "
                "flat, give an --arena X0,Y0,X1,Y1"
            )
        return cls(tuple(low.tolist()), tuple(high.tolist()))

    def contains(self, p: np.ndarray) -> bool:
        return bool(np.all(p >= self.low) and np.all(p <= self.high))


class WaypointPath:
    """Random waypoint for one robot (module docstring); legs are drawn as time needs them."""

    def __init__(
        self, robot: str, start: np.ndarray, arena: Arena, speed: float, pause_s: float,
        seed: int,
    ) -> None:  # fmt: skip
        start = np.asarray(start, dtype=np.float64)
        if len(start) != len(arena.low):
            raise MotionError(
                f"robot {robot!r} has a {len(start)}D position and the arena is {len(arena.low)}D"
            )
        if not arena.contains(start):
            raise MotionError(
                f"robot {robot!r} starts at {tuple(start.tolist())}, outside the arena "
                f"{arena.low}..{arena.high}"
            )
        if not (math.isfinite(speed) and speed > 0):
            raise MotionError(f"--speed must be a finite number > 0, not {speed!r}")
        if not (math.isfinite(pause_s) and pause_s >= 0):
            raise MotionError(f"--pause-s must be a finite number >= 0, not {pause_s!r}")
        self.robot, self.arena, self.speed, self.pause_s, self.seed = (
            robot, arena, speed, pause_s, seed
        )  # fmt: skip
        # leg k: leaves points[k] at departs[k], reaches points[k + 1] at arrives[k]
        self.points = [start]
        self.departs: list[float] = [0.0]
        self.arrives: list[float] = []

    def waypoint(self, k: int) -> np.ndarray:
        """The k-th waypoint (k = 0 is the first one it goes to)."""
        low, high = np.array(self.arena.low), np.array(self.arena.high)
        u = [uniform(WAYPOINT_TAG, self.seed, self.robot, k, a) for a in range(len(low))]
        return low + (high - low) * np.array(u)

    def _extend(self, t: float) -> None:
        while len(self.arrives) < len(self.departs) or self.departs[-1] <= t:
            if len(self.arrives) == len(self.departs):  # at a waypoint: pause, then leave
                self.departs.append(self.arrives[-1] + self.pause_s)
                continue
            k = len(self.arrives)
            nxt = self.waypoint(k)
            length = float(np.linalg.norm(nxt - self.points[-1]))
            self.points.append(nxt)
            self.arrives.append(self.departs[-1] + length / self.speed)

    def at(self, t: float) -> np.ndarray:
        _check_time(t)
        self._extend(t)
        k = bisect.bisect_right(self.departs, t) - 1  # the leg it is on (or paused after)
        t0, t1 = self.departs[k], self.arrives[k]
        if t >= t1:
            return self.points[k + 1].copy()
        frac = (t - t0) / (t1 - t0)
        return self.points[k] + frac * (self.points[k + 1] - self.points[k])


class RigidPath:
    """One robot of a formation under a rigid motion (module docstring)."""

    def __init__(
        self, start: np.ndarray, centroid: np.ndarray, velocity: Sequence[float],
        turn_rate: float,
    ) -> None:  # fmt: skip
        self.start = np.asarray(start, dtype=np.float64)
        self.centroid = np.asarray(centroid, dtype=np.float64)
        dim = len(self.start)
        if len(velocity) not in {2, dim}:
            raise MotionError(
                f"--velocity has {len(velocity)} components; the positions are {dim}D"
            )
        if not all(math.isfinite(v) for v in velocity) or not math.isfinite(turn_rate):
            raise MotionError("--velocity and --turn-rate must be finite numbers")
        self.velocity = np.zeros(dim)
        self.velocity[: len(velocity)] = velocity
        self.turn_rate = float(turn_rate)

    def at(self, t: float) -> np.ndarray:
        _check_time(t)
        rel = self.start - self.centroid
        c, s = math.cos(self.turn_rate * t), math.sin(self.turn_rate * t)
        turned = rel.copy()
        turned[0], turned[1] = c * rel[0] - s * rel[1], s * rel[0] + c * rel[1]
        return self.centroid + self.velocity * t + turned


class TrajectoryPath:
    """Points at increasing times, linearly interpolated (module docstring)."""

    def __init__(self, times: Sequence[float] | np.ndarray, points: np.ndarray) -> None:
        self.times = np.asarray(times, dtype=np.float64)
        self.points = np.asarray(points, dtype=np.float64)
        if len(self.times) == 0 or len(self.times) != len(self.points):
            raise MotionError("a trajectory needs one point per time, at least one")
        if np.any(np.diff(self.times) <= 0):
            raise MotionError("a trajectory's times must increase")

    def at(self, t: float) -> np.ndarray:
        _check_time(t)
        return np.array([np.interp(t, self.times, axis) for axis in self.points.T])


def rigid_paths(starts: np.ndarray, velocity: Sequence[float], turn_rate: float) -> list[RigidPath]:
    """The team's paths under one rigid motion about the centroid of ``starts`` [n, d]."""
    centroid = np.asarray(starts, dtype=np.float64).mean(axis=0)
    return [RigidPath(p, centroid, velocity, turn_rate) for p in starts]


def waypoint_paths(
    ids: Sequence[str], starts: np.ndarray, arena: Arena | None, speed: float,
    pause_s: float, seed: int,
) -> list[WaypointPath]:  # fmt: skip
    """Every robot's random waypoint path; the arena defaults to the starts' bounding box."""
    box = arena if arena is not None else Arena.around(np.asarray(starts, dtype=np.float64))
    return [WaypointPath(r, p, box, speed, pause_s, seed) for r, p in zip(ids, starts, strict=True)]


def positions(paths: Sequence[Path], t: float) -> np.ndarray:
    """The team's positions [n, d] at time ``t``."""
    return np.stack([p.at(t) for p in paths])
