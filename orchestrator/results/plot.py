"""The topology picture with each robot's estimate on its node (the paper's first figure),
and a moving team's pictures: its timeline (`draw_timeline`: ``orchestrator motion``), how
the robots' estimates tracked the true lambda_2 (`draw_tracking`: a moving run's
``tracking.png``) and a strip of the team's positions and links at a few rounds
(`draw_snapshots`: ``snapshots.png``, a moving run's and ``orchestrator motion --out``'s).

Written only when matplotlib imports (every ``draw_*`` returns None otherwise; the
``*_figure`` functions, which build the figure without writing it, need it).
Positions come from the topology file; robots without one are placed on a circle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agent.world import Timeline
from orchestrator.results.summary import TimelineInfo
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


#: panels of the snapshot strip (fewer when the timeline has fewer rounds)
SNAPSHOTS = 6
#: the tracking picture's error axis: errors below it are drawn at it (log scale)
ERROR_FLOOR = 1e-4
_MEDIAN, _AGREED, _TRUTH, _ROBOT = "#e07b00", "#2ca02c", "#1f3f8f", "#9a9a9a"


def snapshot_rounds(rounds: int, panels: int = SNAPSHOTS) -> list[int]:
    """About ``panels`` rounds evenly spread over ``rounds``, the first and last included."""
    if rounds <= 0:
        return []
    k = max(1, min(panels, rounds))
    return sorted({round(i * (rounds - 1) / max(1, k - 1)) for i in range(k)})


def _shade_disconnected(ax: Any, t: np.ndarray, off: Sequence[bool], period: float) -> int:
    """A red band over every disconnected round (runs of them as one band); how many."""
    bands, r = 0, 0
    while r < len(off):
        if off[r]:
            end = r
            while end + 1 < len(off) and off[end + 1]:
                end += 1
            ax.axvspan(t[r], t[end] + period, color=_COLORS["killed"], alpha=0.15, lw=0)
            bands += 1
            r = end
        r += 1
    return bands


def _values(xs: Sequence[float | None]) -> np.ndarray:
    return np.array([np.nan if x is None else float(x) for x in xs], dtype=float)


# long: one figure, two panels, each series drawn and labelled in turn
def tracking_figure(
    rows: TimelineInfo, held: Mapping[str, Sequence[float | None]], title: str
) -> Any:
    """The tracking picture's figure: above, the true lambda_2 per round (disconnected rounds
    shaded), each robot's held estimate (light), the robots' median, the agreed value where
    they all held one and the run's interval on its last round; below, the median's error
    (relative, absolute on disconnected rounds; log scale, floored at `ERROR_FLOOR`)."""
    plt = _pyplot()
    t = np.asarray(rows.t_s, dtype=float)
    period = float(t[1] - t[0]) if len(t) > 1 else 1.0
    off = [not c for c in rows.connected]
    fig, (top, bottom) = plt.subplots(
        2, 1, sharex=True, figsize=(9, 6.5), gridspec_kw={"height_ratios": [3, 2]}
    )
    n = max(1, len(held))
    alpha = max(0.08, min(0.5, 4.0 / n))
    for k, values in enumerate(held.values()):
        top.step(t, _values(values), where="post", color=_ROBOT, lw=0.7, alpha=alpha,
                 gid="robot", label="each robot's held estimate" if k == 0 else None)  # fmt: skip
    top.step(t, rows.lambda2, where="post", color=_TRUTH, lw=2.0, label="true lambda_2")
    top.step(t, _values(rows.median), where="post", color=_MEDIAN, lw=1.6,
             label="robots' median")  # fmt: skip
    agreed = _values(rows.agreed)
    if np.isfinite(agreed).any():
        top.plot(t, agreed, ".", color=_AGREED, ms=4, label="agreed (all hold one value)")
    for r, (lo, hi) in enumerate(zip(rows.lo, rows.hi, strict=True)):
        if lo is not None and hi is not None:
            mid = (lo + hi) / 2
            top.errorbar([t[r]], [mid], yerr=[[mid - lo], [hi - mid]], fmt="none",
                         ecolor=_AGREED, capsize=4, lw=1.5, label="agreed interval")  # fmt: skip
    if any(off):
        _shade_disconnected(top, t, off, period)
        top.plot([], [], color=_COLORS["killed"], alpha=0.3, lw=6, label="disconnected (0)")
    top.set_ylabel("lambda_2")
    top.set_title(title, fontsize=10)
    top.legend(fontsize=7, loc="best")
    top.grid(True, alpha=0.3)
    err = _values(rows.error)
    shown = np.maximum(err, ERROR_FLOOR)
    on = np.array(rows.connected, dtype=bool)
    bottom.step(t, np.where(on, shown, np.nan), where="post", color=_MEDIAN,
                label="relative |median - lambda_2| / lambda_2")  # fmt: skip
    if any(off):
        bottom.plot(t[~on], shown[~on], "x", color=_COLORS["killed"], ms=4,
                    label="absolute |median| (disconnected)")  # fmt: skip
        _shade_disconnected(bottom, t, off, period)
    bottom.set_yscale("log")
    bottom.set_ylabel(f"median's error (< {ERROR_FLOOR:g} at {ERROR_FLOOR:g})")
    bottom.set_xlabel("t (s)")
    bottom.grid(True, which="both", alpha=0.3)
    bottom.legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def draw_tracking(
    rows: TimelineInfo, held: Mapping[str, Sequence[float | None]], title: str, path: Path
) -> Path | None:
    """Write `tracking_figure` to ``path``; None when matplotlib is not installed."""
    plt = _pyplot()
    if plt is None:
        return None
    fig = tracking_figure(rows, held, title)
    try:
        return _save(plt, fig, path, 100)
    finally:
        plt.close(fig)


def _components(tl: Timeline, r: int) -> list[int]:
    """Per robot (in ``tl.ids`` order) its component's index at round r, the largest 0."""
    index = {rid: k for k, rid in enumerate(tl.ids)}
    parent = list(range(len(tl.ids)))

    def root(k: int) -> int:
        while parent[k] != k:
            parent[k] = parent[parent[k]]
            k = parent[k]
        return k

    for a, b in tl.links[r]:
        parent[root(index[a])] = root(index[b])
    roots = [root(k) for k in range(len(tl.ids))]
    by_size = sorted(set(roots), key=lambda x: (-roots.count(x), x))
    rank = {x: i for i, x in enumerate(by_size)}
    return [rank[x] for x in roots]


# long: one panel per round, each with its links, robots, labels and title
def snapshots_figure(tl: Timeline, title: str, panels: int = SNAPSHOTS) -> Any:
    """The snapshot strip's figure: one panel per `snapshot_rounds` round with the robots at
    their positions (x, y) and that round's links, the same axes in every panel; each titled
    with its round, time and true lambda_2; a disconnected round's title says so in red, its
    frame is red and its robots are coloured by component (the largest blue)."""
    from matplotlib.collections import LineCollection

    plt = _pyplot()
    picks = snapshot_rounds(tl.rounds, panels)
    n = len(tl.ids)
    fig, axes = plt.subplots(1, len(picks), figsize=(2.9 * len(picks), 3.4), squeeze=False)
    xy = np.asarray(tl.positions, dtype=float)[..., :2]
    lo, hi = xy.reshape(-1, 2).min(axis=0), xy.reshape(-1, 2).max(axis=0)
    pad = 0.06 * float(max(hi - lo)) + 1e-9
    index = {rid: k for k, rid in enumerate(tl.ids)}
    size = float(np.clip(900.0 / max(n, 1), 8.0, 120.0))
    palette = [_COLORS["done"], _OTHER, "#8e44ad", "#16a085", "#7f8c8d"]
    for ax, r in zip(axes[0], picks, strict=True):
        p = xy[r]
        segs = [(p[index[a]], p[index[b]]) for a, b in tl.links[r]]
        lw = 1.0 if n <= 30 else 0.5
        ax.add_collection(LineCollection(segs, colors="#aaaaaa", linewidths=lw, zorder=1))
        split = bool(tl.lambda2[r] == 0.0)
        comp = _components(tl, r) if split else [0] * n
        colors = [palette[min(c, len(palette) - 1)] for c in comp]
        ax.scatter(p[:, 0], p[:, 1], s=size, c=colors, zorder=2, edgecolors="none")
        if n <= 20:
            for k, rid in enumerate(tl.ids):
                ax.annotate(rid, (p[k, 0], p[k, 1]), ha="center", va="center", fontsize=6,
                            color="white", zorder=3)  # fmt: skip
        head = f"round {r}, t = {tl.time(r):g} s\nlambda_2 = {tl.lambda2[r]:.3f}"
        if split:
            head += " (disconnected)"
            for spine in ax.spines.values():
                spine.set_edgecolor(_COLORS["killed"])
                spine.set_linewidth(2.0)
        ax.set_title(head, fontsize=8, color=_COLORS["killed"] if split else "black")
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
        ax.set_aspect("equal", adjustable="box")
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


def draw_snapshots(tl: Timeline, title: str, path: Path) -> Path | None:
    """Write `snapshots_figure` to ``path``; None when matplotlib is not installed."""
    plt = _pyplot()
    if plt is None:
        return None
    fig = snapshots_figure(tl, title)
    try:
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


def paths_figure(tl: Timeline, goals: np.ndarray, title: str, killed: Sequence[str] = ()) -> Any:
    """A team that acts: every robot's path (its logged positions), its start (circle), its
    goal (cross) and the links of the last round; a killed robot's path ends in a red x."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(7, 6))
    pos = tl.positions
    index = {rid: k for k, rid in enumerate(tl.ids)}
    for a, b in tl.links[-1]:
        if a in killed or b in killed:
            continue
        p, q = pos[-1, index[a]], pos[-1, index[b]]
        ax.plot([p[0], q[0]], [p[1], q[1]], color="0.8", lw=0.8, zorder=1)
    for k, rid in enumerate(tl.ids):
        line = ax.plot(pos[:, k, 0], pos[:, k, 1], lw=1.2, zorder=2)[0]
        colour = line.get_color()
        ax.plot(*pos[0, k, :2], "o", color=colour, ms=5, zorder=3)
        ax.plot(*goals[k, :2], "x", color=colour, ms=7, zorder=3)
        if rid in killed:
            ax.plot(*pos[-1, k, :2], "x", color="red", ms=10, mew=2, zorder=4)
    ax.set_aspect("equal")
    ax.set_title(title + "\n(o start, x goal, grey: the last round's links)", fontsize=9)
    return fig


def draw_paths(
    tl: Timeline, goals: np.ndarray, title: str, path: Path, killed: Sequence[str] = ()
) -> Path | None:
    """Write `paths_figure` to ``path``; None when matplotlib is not installed."""
    plt = _pyplot()
    if plt is None:
        return None
    fig = paths_figure(tl, goals, title, killed)
    try:
        return _save(plt, fig, path, 100)
    finally:
        plt.close(fig)
