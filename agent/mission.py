"""Mission files and the mission generator, numpy only: where each robot starts and where it
must go, the radio range and the speed limit.

A mission file is JSON (docs/mission.md)::

    {"format": "gnn-lambda2-mission", "version": 1, "name": "spread10-s1",
     "range": 2.5, "speed": 0.25,
     "robots": [{"id": "0", "start": [0.1, -0.2], "goal": [6.3, 4.0]}, ...],
     "meta": {...}}

``range`` R > 0 is the radio range (a link where two robots are closer than R), ``speed``
V > 0 the speed limit in position units per second, ``robots`` at least two robots, each an
id (agent/keys.py's id rule, unique), a ``start`` and a ``goal`` of two finite numbers.
``name`` is a string and ``meta`` an optional object (the generator's parameters); any other
key is an error, and so is a start formation disconnected under the range. `load` raises a
one-line `MissionError` naming the file and what is wrong; `write` writes what `load` reads.

`generate(kind, robots, seed)` draws a mission (numpy, seeded: the same arguments give the
same file). The start is a cluster: a jittered square lattice of spacing 1 (each robot within
0.2 of its lattice point, centred on the origin), which the default range ``RANGE`` = 2.5
links well (each robot to the robots within 2.5 lattice steps). Kinds:

- ``spread``: goals uniform in a square of side ``SPREAD`` x R sqrt(n) about the start
  (mean goal spacing 1.5 R): going straight disconnects the team, which cannot reach every
  goal and stay connected;
- ``split``: the team is cut in two halves by x; the left half is sent ``SPLIT`` x R sqrt(n)
  to the left, the right half as far to the right, each half keeping its shape: going
  straight disconnects it;
- ``march``: the whole formation turned by up to 20 degrees about its centroid and moved
  ``MARCH`` x R in a random direction: going straight keeps it connected (the control case
  for the time to the goals).

A draw that does not do what its kind says under the ``goal`` controller (agent/closed_loop.py
`straight_disconnects`) is drawn again, up to ``TRIES`` times.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.closed_loop import closed_loop
from agent.files import read_json_file
from agent.formations import connected
from agent.graphs import geometric_links
from agent.keys import is_id

FORMAT, VERSION = "gnn-lambda2-mission", 1
KINDS = ("spread", "split", "march")
RANGE, SPEED = 2.5, 0.25  # the generator's defaults: position units, units per second
SPREAD, SPLIT, MARCH = 1.5, 1.0, 4.0  # sizes of the kinds, in ranges (module docstring)
TRIES = 20
MAX_ROBOTS = 1000
MAX_BYTES = 16 << 20
_KEYS = {"format", "version", "name", "range", "speed", "robots", "meta"}
_ROBOT_KEYS = {"id", "start", "goal"}


class MissionError(ValueError):
    """A mission that cannot be used; the message is one line."""


@dataclass(frozen=True)
class Mission:
    """Robots' starts and goals under a range and a speed limit (module docstring)."""

    name: str
    radius: float  # the radio range R
    speed: float  # the speed limit V, position units per second
    robots: tuple[tuple[str, tuple[float, float], tuple[float, float]], ...]  # id, start, goal
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def ids(self) -> tuple[str, ...]:
        return tuple(r[0] for r in self.robots)

    @property
    def starts(self) -> np.ndarray:
        """[n, 2]"""
        return np.array([r[1] for r in self.robots], dtype=np.float64)

    @property
    def goals(self) -> np.ndarray:
        """[n, 2]"""
        return np.array([r[2] for r in self.robots], dtype=np.float64)

    def __len__(self) -> int:
        return len(self.robots)

    def to_dict(self) -> dict[str, Any]:
        data: dict[str, Any] = {
            "format": FORMAT, "version": VERSION, "name": self.name, "range": self.radius,
            "speed": self.speed,
            "robots": [{"id": i, "start": list(s), "goal": list(g)} for i, s, g in self.robots],
        }  # fmt: skip
        if self.meta:
            data["meta"] = self.meta
        return data


def _number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _point(value: Any, what: str) -> tuple[float, float]:
    if not (isinstance(value, list) and len(value) == 2 and all(_number(x) for x in value)):
        raise MissionError(f"{what} must be [x, y], two finite numbers, not {value!r}")
    return float(value[0]), float(value[1])


def _robot(item: Any, k: int) -> tuple[str, tuple[float, float], tuple[float, float]]:
    if not isinstance(item, dict):
        raise MissionError(f"robots[{k}] must be an object with id, start and goal")
    unknown = sorted(set(item) - _ROBOT_KEYS)
    if unknown:
        raise MissionError(f"robots[{k}] has unknown key(s) {unknown}; allowed: id, start, goal")
    missing = sorted(_ROBOT_KEYS - set(item))
    if missing:
        raise MissionError(f"robots[{k}] lacks {missing}")
    if not is_id(item["id"]):
        raise MissionError(f"robots[{k}] has a bad id {item['id']!r} (letters, digits, _ and -)")
    where = f"robot {item['id']!r}"
    return (
        item["id"],
        _point(item["start"], f"{where}'s start"),
        _point(item["goal"], f"{where}'s goal"),
    )


def from_dict(data: Any) -> Mission:
    """A mission from a parsed file; MissionError (one line, without the file) otherwise."""
    if not isinstance(data, dict):
        raise MissionError("a mission is a JSON object")
    unknown = sorted(set(data) - _KEYS)
    if unknown:
        raise MissionError(f"unknown key(s) {unknown}; allowed: {sorted(_KEYS)}")
    if data.get("format") != FORMAT:
        raise MissionError(f"'format' must be {FORMAT!r}, not {data.get('format')!r}")
    if data.get("version") != VERSION or isinstance(data.get("version"), bool):
        raise MissionError(f"'version' must be {VERSION}, not {data.get('version')!r}")
    name = data.get("name", "mission")
    if not isinstance(name, str):
        raise MissionError(f"'name' must be a string, not {name!r}")
    for key in ("range", "speed"):
        if not (_number(data.get(key)) and data[key] > 0):
            raise MissionError(f"{key!r} must be a finite number > 0, not {data.get(key)!r}")
    items = data.get("robots")
    if not isinstance(items, list) or len(items) < 2:
        raise MissionError("'robots' must list at least 2 robots")
    meta = data.get("meta", {})
    if not isinstance(meta, dict):
        raise MissionError(f"'meta' must be an object, not {meta!r}")
    robots = tuple(_robot(item, k) for k, item in enumerate(items))
    seen: set[str] = set()
    for rid, _, _ in robots:
        if rid in seen:
            raise MissionError(f"robot id {rid!r} is listed twice")
        seen.add(rid)
    mission = Mission(name, float(data["range"]), float(data["speed"]), robots, meta)
    if not connected(geometric_links(mission.starts, mission.radius)):
        raise MissionError(
            f"the start formation is disconnected under the range {mission.radius:g}: "
            "some robots start out of reach of the others"
        )
    return mission


def load(path: str | Path) -> Mission:
    """The mission of file ``path``; MissionError ``<path>: <what is wrong>`` otherwise."""
    try:
        return from_dict(read_json_file(path, MAX_BYTES))
    except MissionError as exc:
        raise MissionError(f"{path}: {exc}") from None
    except json.JSONDecodeError as exc:
        raise MissionError(f"{path}: not valid JSON ({exc.msg}, line {exc.lineno})") from None
    except UnicodeDecodeError:
        raise MissionError(f"{path}: not UTF-8 text") from None
    except OSError as exc:
        raise MissionError(f"{path}: cannot read ({exc.strerror or exc})") from None


def write(path: str | Path, mission: Mission) -> None:
    """Write ``mission`` as a mission file (the one writer)."""
    data = mission.to_dict()
    robots = ",\n".join("  " + json.dumps(r) for r in data.pop("robots"))
    head = json.dumps(data, indent=1)[:-2]  # without its closing brace
    Path(path).write_text(f'{head},\n "robots": [\n{robots}\n ]\n}}\n', encoding="utf-8")


def cluster(n: int, rng: np.random.Generator) -> np.ndarray:
    """n robots on a jittered square lattice of spacing 1, centred on the origin [n, 2]."""
    cols = math.ceil(math.sqrt(n))
    grid = np.array([(k % cols, k // cols) for k in range(n)], dtype=np.float64)
    pos = grid + rng.uniform(-0.2, 0.2, size=grid.shape)
    return pos - pos.mean(axis=0)


def straight_disconnects(mission: Mission, period_s: float = 0.2) -> bool:
    """Whether the ``goal`` controller (straight to the goals) ever disconnects the team."""
    starts, goals = mission.starts, mission.goals
    far = float(np.linalg.norm(goals - starts, axis=1).max())
    rounds = math.ceil((far / mission.speed + 10.0) / period_s)
    run = closed_loop(starts, goals, mission.radius, mission.speed, "goal", rounds, period_s)
    return bool((run.lambda2 == 0.0).any())


def _goals(kind: str, starts: np.ndarray, radius: float, rng: np.random.Generator) -> np.ndarray:
    n = len(starts)
    if kind == "spread":
        side = SPREAD * radius * math.sqrt(n)
        return rng.uniform(-side / 2, side / 2, size=starts.shape)
    if kind == "split":
        left = np.argsort(starts[:, 0], kind="stable")[: n // 2]
        shift = np.full(n, SPLIT * radius * math.sqrt(n))
        shift[left] *= -1
        return starts + np.stack([shift, np.zeros(n)], axis=1)
    turn, heading = rng.uniform(-math.pi / 9, math.pi / 9), rng.uniform(0, 2 * math.pi)
    c, s = math.cos(turn), math.sin(turn)
    turned = starts @ np.array([[c, s], [-s, c]])
    return turned + MARCH * radius * np.array([math.cos(heading), math.sin(heading)])


def generate(
    kind: str, robots: int, seed: int = 0, radius: float | None = None,
    speed: float | None = None,
) -> Mission:  # fmt: skip
    """A ``kind`` mission of ``robots`` robots (module docstring); MissionError (one line)
    for bad arguments."""
    if kind not in KINDS:
        raise MissionError(f"--kind must be one of {KINDS}, not {kind!r}")
    if not 2 <= robots <= MAX_ROBOTS:
        raise MissionError(f"--robots must be 2 to {MAX_ROBOTS}, not {robots}")
    radius = RANGE if radius is None else radius
    speed = SPEED if speed is None else speed
    for name, value in (("--range", radius), ("--speed", speed)):
        if not (math.isfinite(value) and value > 0):
            raise MissionError(f"{name} must be a finite number > 0, not {value!r}")
    rng = np.random.default_rng(seed)
    for tries in range(1, TRIES + 1):
        starts = np.round(cluster(robots, rng), 3)
        goals = np.round(_goals(kind, starts, radius, rng), 3)
        if not connected(geometric_links(starts, radius)):
            raise MissionError(f"--range {radius:g} leaves the start cluster disconnected")
        meta = {"generator": kind, "robots": robots, "seed": seed, "draw": tries}
        ids = [str(k) for k in range(robots)]
        mission = Mission(
            f"{kind}{robots}-s{seed}", radius, speed,
            tuple((i, (float(s[0]), float(s[1])), (float(g[0]), float(g[1])))
                  for i, s, g in zip(ids, starts, goals, strict=True)),
            meta,
        )  # fmt: skip
        cuts = straight_disconnects(mission)
        if cuts == (kind != "march"):
            mission.meta["straight_disconnects"] = cuts
            return mission
    raise MissionError(f"no {kind} mission of {robots} robots in {TRIES} draws (seed {seed})")
