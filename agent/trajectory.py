"""A trajectory file, numpy only: where each robot is at given times (a simulator's or an
experiment's log), read into one agent/motion.py `TrajectoryPath` per robot.

CSV (UTF-8), a header line ``t,robot,x,y`` or ``t,robot,x,y,z`` (spaces around the commas
allowed), then one row per robot per time: ``t`` in seconds (a finite number >= 0), the
robot's id as in the topology file, its coordinates (finite numbers, the topology file's
units). Rows of different robots may interleave; each robot's times must increase strictly
down the file. Every robot of the team needs at least one row, and a row naming a robot the
team lacks is an error. Blank lines and lines starting with ``#`` are skipped. Between its
times a robot moves linearly; before its first time it is at its first point, after its last
at its last. Every problem is one `MotionError` line naming the file (and the line).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from agent.files import read_regular_file
from agent.motion import MotionError, TrajectoryPath

MAX_BYTES = 64 << 20
HEADERS = (("t", "robot", "x", "y"), ("t", "robot", "x", "y", "z"))


def _numbers(cells: Sequence[str], where: str) -> list[float]:
    out = []
    for cell in cells:
        try:
            value = float(cell)
        except ValueError:
            raise MotionError(f"{where}: {cell!r} is not a number") from None
        if not math.isfinite(value):
            raise MotionError(f"{where}: {cell!r} is not a finite number")
        out.append(value)
    return out


def parse_trajectory(text: str, ids: Sequence[str], source: str) -> list[TrajectoryPath]:
    """The paths of robots ``ids`` (in that order) from a trajectory file's text."""
    rows: dict[str, list[list[float]]] = {rid: [] for rid in ids}
    header: tuple[str, ...] | None = None
    for lineno, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        cells = [c.strip() for c in line.split(",")]
        where = f"{source}: line {lineno}"
        if header is None:
            if tuple(cells) not in HEADERS:
                raise MotionError(
                    f"{where}: the header must be 't,robot,x,y' or 't,robot,x,y,z', not {line!r}"
                )
            header = tuple(cells)
            continue
        if len(cells) != len(header):
            raise MotionError(f"{where}: {len(cells)} values, the header has {len(header)}")
        rid = cells[1]
        if rid not in rows:
            raise MotionError(f"{where}: robot {rid!r} is not in the team")
        t, *point = _numbers([cells[0], *cells[2:]], where)
        if t < 0:
            raise MotionError(f"{where}: time {t:g} is negative")
        if rows[rid] and t <= rows[rid][-1][0]:
            raise MotionError(
                f"{where}: robot {rid}'s time {t:g} does not increase (its last was "
                f"{rows[rid][-1][0]:g})"
            )
        rows[rid].append([t, *point])
    if header is None:
        raise MotionError(f"{source}: empty trajectory (no header 't,robot,x,y')")
    missing = [rid for rid in ids if not rows[rid]]
    if missing:
        more = f" (and {len(missing) - 1} more)" if len(missing) > 1 else ""
        raise MotionError(f"{source}: robot {missing[0]!r}{more} has no row")
    paths = []
    for rid in ids:
        table = np.array(rows[rid])
        paths.append(TrajectoryPath(table[:, 0], table[:, 1:]))
    return paths


def read_trajectory(path: str | Path, ids: Sequence[str]) -> list[TrajectoryPath]:
    """Read and check a trajectory file (module docstring) for robots ``ids``."""
    try:
        text = read_regular_file(path, MAX_BYTES).decode("utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise MotionError(f"{path}: cannot read the trajectory ({why})") from None
    return parse_trajectory(text, ids, str(path))
