"""A run's per-robot logs as one long table: ``orchestrator logs RUN_DIR --csv [-o FILE]``.

One row per robot per round it logged (model rounds 0..T-1, then agreement rounds T..), robots
in the topology's order, rounds in log order; columns `COLUMNS`:

* ``robot``: the robot's id; ``round``: the round;
* ``estimate``: the robot's estimate logged in that round record (docs/protocol.md), empty
  where there is none (every ``agree`` row, a model round without one);
* ``agreed``: the agreed estimate so far (``agree`` rows), empty elsewhere;
* ``truth``: the lambda_2 the run scores this robot against (summary.json's per-robot
  ``truth``: its group's when robots were lost), else the topology's (no summary.json, or a
  robot the summary has no truth for);
* ``partial``: ``true`` for a learned model's estimate before its last model round (never its
  answer), ``false`` otherwise;
* ``estimator``: gnn, classical or flood (the robot's ``start`` record).

``pandas.read_csv(path)`` loads it as it is: empty cells are NaN, ``partial`` is bool.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterator
from pathlib import Path
from typing import Any, TextIO

COLUMNS = ("robot", "round", "estimate", "agreed", "truth", "partial", "estimator")


class LogsError(ValueError):
    """The run directory cannot be read (one line for the user)."""


def _records(path: Path) -> Iterator[dict[str, Any]]:
    """A robot log's records; a line that is not a JSON object is skipped (a log is valid
    JSON lines up to its last record, whatever ended the robot)."""
    with path.open(encoding="utf-8", errors="replace") as f:
        for line in f:
            try:
                rec = json.loads(line)
            except ValueError:
                continue
            if isinstance(rec, dict):
                yield rec


def _number(x: Any) -> float | None:
    if isinstance(x, bool) or not isinstance(x, int | float) or not math.isfinite(x):
        return None
    return float(x)


def _truths(run_dir: Path) -> tuple[list[str], dict[str, float | None]]:
    """The robots in the topology's order and the truth each is scored against."""
    topo = run_dir / "topology.json"
    ids: list[str] = []
    default: float | None = None
    if topo.is_file():
        from orchestrator.formats import load_topology

        team = load_topology(topo)
        ids, default = list(team.ids), float(team.lambda2())
    truths: dict[str, float | None] = dict.fromkeys(ids, default)
    summary = run_dir / "summary.json"
    if summary.is_file():
        try:
            robots = json.loads(summary.read_text(encoding="utf-8")).get("robots") or {}
        except ValueError:
            robots = {}
        for rid, r in robots.items():
            truth = _number(r.get("truth")) if isinstance(r, dict) else None
            truths[str(rid)] = truth if truth is not None else default
    return ids, truths


def rows(run_dir: Path) -> Iterator[dict[str, Any]]:
    """The table's rows (module docstring), as dicts keyed by `COLUMNS`; raises LogsError
    (before the first row) when ``run_dir`` is not a run directory."""
    logs = run_dir / "robots"
    if not logs.is_dir():
        raise LogsError(f"{run_dir}: not a run directory (no robots/ in it)")
    ids, truths = _truths(run_dir)
    found = {p.stem: p for p in logs.glob("*.jsonl") if p.is_file()}  # no FIFO: never blocks
    order = [r for r in ids if r in found] + sorted(set(found) - set(ids))
    return _rows(order, found, truths)


def _rows(
    order: list[str], found: dict[str, Path], truths: dict[str, float | None]
) -> Iterator[dict[str, Any]]:
    for rid in order:
        estimator = None
        for rec in _records(found[rid]):
            kind = rec.get("type")
            if kind == "start":
                estimator = rec.get("estimator")
            if kind not in ("round", "agree") or not isinstance(rec.get("round"), int):
                continue
            yield {
                "robot": rid,
                "round": rec["round"],
                "estimate": _number(rec.get("estimate")) if kind == "round" else None,
                "agreed": _number(rec.get("agreed")) if kind == "agree" else None,
                "truth": truths.get(rid),
                "partial": rec.get("partial") is True,
                "estimator": estimator,
            }


def write_csv(run_dir: Path, out: TextIO) -> int:
    """Write the table as CSV (a header, then the rows) to ``out``; how many rows."""
    table = rows(run_dir)  # checks run_dir before anything is written
    writer = csv.writer(out, lineterminator="\n")
    writer.writerow(COLUMNS)
    n = 0
    for row in table:
        cells = [row[c] for c in COLUMNS]
        writer.writerow(
            ["" if v is None else ("true" if v else "false") if isinstance(v, bool) else v
             for v in cells]
        )  # fmt: skip
        n += 1
    return n
