"""``orchestrator motion TEAM --motion MODEL``: what a motion does to a team, before any robot
runs it (docs/orchestrator.md, Moving teams).

The robots start at the team file's positions (a trajectory gives its own), move as
agent/motion.py says, and round r is at t = r x period (agent/world.py `timeline`: the graph
of each round is the unit disk of its positions under the team's range). `preview` gives the
timeline, `report` its lines (link changes, time disconnected, the true lambda_2), `write`
the files: ``timeline.csv`` (one row per round), ``positions.csv`` (every robot at every
round, itself a trajectory file), ``timeline.png`` and ``snapshots.png`` (the team's positions
and links at a few rounds; both when matplotlib imports).
"""

from __future__ import annotations

import argparse
import csv
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from agent.config import (
    INT,
    PATH,
    TIMEOUT,
    add_options,
    check_durations,
    check_int,
    opt,
    values_from,
)
from agent.world import MotionOptions, Timeline, timeline
from orchestrator.results.plot import draw_snapshots, draw_timeline
from orchestrator.topology import Topology, TopologyError

#: the most rounds a preview computes (each is an eigenvalue solve of the team's Laplacian)
MAX_PREVIEW_ROUNDS = 100_000


@dataclass(frozen=True)
class PreviewOptions:
    """The preview's own options (the motion's are agent/world.py `MotionOptions`)."""

    period_ms: float = opt(
        500.0, "the round period, as orchestrator run --period-ms: round r is at t = r x "
        "period", TIMEOUT, metavar="MS",
    )  # fmt: skip
    rounds: int = opt(120, f"rounds to compute, 1..{MAX_PREVIEW_ROUNDS}", INT, metavar="N")
    seed: int = opt(0, "run seed, as orchestrator run --seed (the waypoints derive from it)", INT)
    out: Path | None = opt(
        None, "write timeline.csv, positions.csv, timeline.png and snapshots.png to this "
        "folder", PATH,
        metavar="DIR",
    )  # fmt: skip

    def validate(self) -> PreviewOptions:
        check_durations(self)
        check_int("rounds", self.rounds, 1, MAX_PREVIEW_ROUNDS)
        if isinstance(self.seed, bool) or not isinstance(self.seed, int):
            raise ValueError(f"--seed must be an integer, not {self.seed!r}")
        return self


def add_preview_options(parser: argparse.ArgumentParser) -> None:
    add_options(parser, PreviewOptions)


def preview_values(ns: argparse.Namespace) -> PreviewOptions:
    return replace(PreviewOptions(), **values_from(ns, PreviewOptions)).validate()


def preview(topology: Topology, motion: MotionOptions, options: PreviewOptions) -> Timeline:
    """The team's timeline under ``motion``; a one-line TopologyError or MotionError."""
    if topology.range is None:
        raise TopologyError(
            f"{topology.source}: no 'range': a moving team's links come from its positions "
            "and a radio range (write one with orchestrator random, or make SHAPE SIZE "
            "--range R)"
        )
    if motion.motion is None:
        raise ValueError("give --motion waypoint, rigid or trajectory")
    starts = np.array([r.pos for r in topology.robots], dtype=np.float64)
    paths = motion.paths(topology.ids, starts, options.seed)
    period_s = options.period_ms / 1000.0
    return timeline(paths, topology.ids, topology.range, period_s, options.rounds, topology.loss)


def report(topology: Topology, motion: MotionOptions, tl: Timeline) -> list[str]:
    """The preview's lines: the run, the link changes, the time disconnected, lambda_2."""
    gained = sum(len(g) for g in tl.gained)
    lost = sum(len(lo) for lo in tl.lost)
    changed = sum(1 for g, lo in zip(tl.gained, tl.lost, strict=True) if g or lo)
    lam = tl.lambda2
    last = tl.time(tl.rounds - 1)
    lines = [
        f"{topology.name}: {motion.motion} motion, {tl.rounds} rounds of "
        f"{tl.period_s * 1000:g} ms (t = 0 to {last:g} s), {len(tl.ids)} robots, range "
        f"{topology.range:g}",
        f"link changes: {tl.changes} ({gained} gained, {lost} lost) in {changed} of "
        f"{tl.rounds - 1} round boundaries; links per round {min(map(len, tl.links))} to "
        f"{max(map(len, tl.links))}",
        f"disconnected: {tl.disconnected} of {tl.rounds} rounds "
        f"({tl.disconnected * tl.period_s:g} s)",
        f"true lambda_2: min {lam.min():.4f}, median {float(np.median(lam)):.4f}, "
        f"max {lam.max():.4f}",
    ]
    if tl.drop is not None:
        lines.append(f"mean drop probability of a link: {float(np.mean(tl.drop)):.3f}")
    return lines


def _pairs(links: tuple[tuple[str, str], ...]) -> str:
    return " ".join(f"{a}:{b}" for a, b in links)


def write_timeline_csv(tl: Timeline, path: Path) -> None:
    """One row per round: round, t_s, links, gained, lost, lambda2, [drop,] gained_links,
    lost_links (``a:b`` pairs separated by spaces)."""
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        drop = tl.drop is not None
        out.writerow(["round", "t_s", "links", "gained", "lost", "lambda2"]
                     + (["drop"] if drop else []) + ["gained_links", "lost_links"])  # fmt: skip
        for r in range(tl.rounds):
            row: list[Any] = [r, repr(tl.time(r)), len(tl.links[r]), len(tl.gained[r])]
            row += [len(tl.lost[r]), f"{tl.lambda2[r]:.6g}"]
            if tl.drop is not None:
                row.append(f"{tl.drop[r]:.6g}")
            out.writerow(row + [_pairs(tl.gained[r]), _pairs(tl.lost[r])])


def write_positions_csv(tl: Timeline, path: Path) -> None:
    """Every robot at every round, as a trajectory file (agent/trajectory.py) reads it."""
    dim = tl.positions.shape[2]
    with path.open("w", newline="", encoding="utf-8") as f:
        out = csv.writer(f)
        out.writerow(["t", "robot", *"xyz"[:dim]])
        for r in range(tl.rounds):
            for k, rid in enumerate(tl.ids):
                out.writerow([repr(tl.time(r)), rid, *(repr(float(x)) for x in tl.positions[r, k])])


def write(tl: Timeline, title: str, folder: Path) -> list[Path]:
    """The preview's files in ``folder`` (made if missing): the CSVs and, with matplotlib,
    the pictures. OSError when it cannot be written."""
    folder.mkdir(parents=True, exist_ok=True)
    write_timeline_csv(tl, folder / "timeline.csv")
    write_positions_csv(tl, folder / "positions.csv")
    written = [folder / "timeline.csv", folder / "positions.csv"]
    pngs = [
        draw_timeline(tl, title, folder / "timeline.png"),
        draw_snapshots(tl, title, folder / "snapshots.png"),
    ]
    return written + [p for p in pngs if p is not None]
