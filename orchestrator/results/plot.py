"""The topology picture with each robot's estimate on its node (the paper's first figure),
and a moving team's timeline (`draw_timeline`: ``orchestrator motion``).

Written only when matplotlib imports (`draw` and `draw_timeline` return None otherwise).
Positions come from the topology file; robots without one are placed on a circle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from agent.world import Timeline
from orchestrator.topology import Topology

_COLORS = {"done": "#4c8cbf", "killed": "#d9534f"}
_OTHER = "#f0ad4e"


def layout(topology: Topology) -> dict[str, tuple[float, float]]:
    """x, y per robot: the file's positions, or a circle when any robot lacks one."""
    if all(r.pos is not None for r in topology.robots):
        return {r.id: (r.pos[0], r.pos[1]) for r in topology.robots if r.pos is not None}
    n = len(topology.robots)
    return {
        r.id: (math.cos(2 * math.pi * k / n), math.sin(2 * math.pi * k / n))
        for k, r in enumerate(topology.robots)
    }


def draw(
    topology: Topology,
    estimates: Mapping[str, float | None],
    statuses: Mapping[str, str],
    title: str,
    path: Path,
) -> Path | None:
    """Write the picture to ``path``; None when matplotlib is not installed."""
    plt = _pyplot()
    if plt is None:
        return None
    pos = layout(topology)
    n = len(topology.robots)
    size = min(12.0, 4.0 + 0.08 * n)
    fig, ax = plt.subplots(figsize=(size, size))
    try:
        for a, b in topology.links:
            lost = statuses.get(a) == "killed" or statuses.get(b) == "killed"
            ax.plot(
                [pos[a][0], pos[b][0]],
                [pos[a][1], pos[b][1]],
                color="#bbbbbb",
                linestyle=":" if lost else "-",
                zorder=1,
            )
        for rid, (x, y) in pos.items():
            status = statuses.get(rid, "")
            ax.scatter([x], [y], s=420, color=_COLORS.get(status, _OTHER), zorder=2)
            ax.annotate(rid, (x, y), ha="center", va="center", color="white", fontsize=8, zorder=3)
            est = estimates.get(rid)
            text = f"{est:.3f}" if est is not None else status or "-"
            ax.annotate(
                text, (x, y), xytext=(0, 15), textcoords="offset points", ha="center", fontsize=8
            )
        ax.set_title(title, fontsize=10)
        ax.set_aspect("equal", adjustable="datalim")
        ax.margins(0.15)
        ax.axis("off")
        return _save(plt, fig, path, 110)
    finally:
        plt.close(fig)


def draw_timeline(tl: Timeline, title: str, path: Path) -> Path | None:
    """lambda_2(t) above the number of links, disconnected rounds shaded; None when
    matplotlib is not installed."""
    plt = _pyplot()
    if plt is None:
        return None
    t = np.array([tl.time(r) for r in range(tl.rounds)])
    fig, (top, bottom) = plt.subplots(2, 1, sharex=True, figsize=(8, 5))
    try:
        top.step(t, tl.lambda2, where="post", color=_COLORS["done"])
        for r in np.nonzero(tl.lambda2 == 0.0)[0]:
            top.axvspan(t[r], t[r] + tl.period_s, color=_COLORS["killed"], alpha=0.2, lw=0)
        top.set_ylabel("true lambda_2")
        top.set_title(title)
        bottom.step(t, [len(lk) for lk in tl.links], where="post", color="#555555")
        changed = [r for r in range(tl.rounds) if tl.gained[r] or tl.lost[r]]
        bottom.plot(t[changed], [len(tl.links[r]) for r in changed], "o", ms=3, color=_OTHER)
        bottom.set_ylabel("links (dots: changed)")
        bottom.set_xlabel("t (s)")
        return _save(plt, fig, path, 100)
    finally:
        plt.close(fig)


def _pyplot() -> Any:
    """matplotlib.pyplot on the Agg backend, or None when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    return plt


def _save(plt: Any, fig: Any, path: Path, dpi: int) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    return path
