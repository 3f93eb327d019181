"""A moving team's pictures without processes (orchestrator/results/plot.py): the snapshot
strip and the tracking picture of a synthetic timeline, one of whose rounds is disconnected,
and ``orchestrator motion --out``'s snapshots.png. The real run's pictures:
tests/orchestrator/test_orch_moving.py."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.world import Timeline, graphs_of
from orchestrator.results import plot
from orchestrator.results.summary import TimelineInfo

pytest.importorskip("matplotlib")

IDS = ("a", "b", "c", "d")
PERIOD_S = 0.5
PNG = b"\x89PNG\r\n\x1a\n"


def synthetic(rounds: int = 9, split: int = 4) -> Timeline:
    """Four robots on a line 0.4 apart (range 0.5); in round ``split`` robot d is 2 away."""
    pos = np.zeros((rounds, len(IDS), 2))
    for r in range(rounds):
        pos[r, :, 0] = [0.0, 0.4, 0.8, 1.2 + 0.005 * r]
    pos[split, 3, 0] = 3.0
    return graphs_of(IDS, pos, 0.5, PERIOD_S)


def rows_of(tl: Timeline) -> tuple[TimelineInfo, dict[str, list[float | None]]]:
    """A timeline record and held estimates as a run would give them: every robot holds the
    truth plus 0.1 from round 1 (nothing in round 0); the last round has an interval."""
    n = tl.rounds
    held: dict[str, list[float | None]] = {
        rid: [None] + [float(x) + 0.1 for x in tl.lambda2[1:]] for rid in IDS
    }
    med = [None] + [float(x) + 0.1 for x in tl.lambda2[1:]]
    err = [None] + [
        0.1 / float(x) if x > 0 else float(x) + 0.1 for x in tl.lambda2[1:]
    ]  # fmt: skip
    rows = TimelineInfo(
        round=tuple(range(n)), t_s=tuple(tl.time(r) for r in range(n)),
        links=tuple(len(lk) for lk in tl.links), lambda2=tuple(float(x) for x in tl.lambda2),
        connected=tuple(bool(x > 0) for x in tl.lambda2), settled=(False,) * n,
        robots=(0,) + (len(IDS),) * (n - 1), median=tuple(med), agreed=tuple(med),
        lo=(None,) * (n - 1) + (0.5,), hi=(None,) * (n - 1) + (0.7,), error=tuple(err),
    )  # fmt: skip
    return rows, held


def test_the_synthetic_timeline_is_disconnected_in_one_round() -> None:
    tl = synthetic()
    assert [bool(x == 0.0) for x in tl.lambda2] == [r == 4 for r in range(tl.rounds)]


def test_snapshot_rounds_spread_evenly_first_and_last_included() -> None:
    assert plot.snapshot_rounds(9) == [0, 2, 3, 5, 6, 8]
    assert plot.snapshot_rounds(120) == [0, 24, 48, 71, 95, 119]
    assert plot.snapshot_rounds(3) == [0, 1, 2] and plot.snapshot_rounds(1) == [0]


def test_the_snapshot_strip_has_a_panel_per_round_and_marks_the_disconnected_one() -> None:
    import matplotlib.pyplot as plt

    tl = synthetic(rounds=11, split=4)  # picks 0, 2, 4, 6, 8, 10: round 4 among them
    fig = plot.snapshots_figure(tl, "synthetic")
    try:
        assert len(fig.axes) == 6
        titles = [ax.get_title() for ax in fig.axes]
        assert [t.split(",")[0] for t in titles] == [f"round {r}" for r in (0, 2, 4, 6, 8, 10)]
        assert "t = 2 s" in titles[2] and "lambda_2 = 0.000 (disconnected)" in titles[2]
        assert [("disconnected" in t) for t in titles] == [False, False, True, False, False, False]
        red = fig.axes[2].spines["left"].get_edgecolor()
        assert red != fig.axes[1].spines["left"].get_edgecolor()
        # that round's links are drawn: two (a-b, b-c), against three in the others
        segs = [len(ax.collections[0].get_segments()) for ax in fig.axes]
        assert segs == [3, 3, 2, 3, 3, 3]
        # the same axes in every panel: the motion shows
        assert len({ax.get_xlim() for ax in fig.axes}) == 1
    finally:
        plt.close(fig)


def test_the_tracking_picture_has_the_truth_the_robots_the_median_and_the_error() -> None:
    import matplotlib.pyplot as plt

    tl = synthetic()
    rows, held = rows_of(tl)
    fig = plot.tracking_figure(rows, held, "synthetic")
    try:
        top, bottom = fig.axes
        labels = [ln.get_label() for ln in top.get_lines()]
        assert labels.count("each robot's held estimate") == 1
        assert len([ln for ln in top.get_lines() if ln.get_gid() == "robot"]) == len(IDS)
        assert "true lambda_2" in labels and "robots' median" in labels
        assert "agreed (all hold one value)" in labels
        # one shaded band for the disconnected round, in both panels, over [2.0, 2.5)
        bands = [p for p in top.patches if p.get_x() == pytest.approx(2.0)]
        assert len(bands) == 1 and bands[0].get_width() == pytest.approx(PERIOD_S)
        assert len(bottom.patches) == 1
        assert bottom.get_yscale() == "log"
        assert any("disconnected" in ln.get_label() for ln in bottom.get_lines())
        assert len(top.containers) == 1  # the interval on the last round
    finally:
        plt.close(fig)


def test_the_pictures_are_written_as_pngs(tmp_path: Path) -> None:
    tl = synthetic()
    rows, held = rows_of(tl)
    a = plot.draw_tracking(rows, held, "t", tmp_path / "tracking.png")
    b = plot.draw_snapshots(tl, "s", tmp_path / "snapshots.png")
    for path in (a, b):
        assert path is not None and path.read_bytes()[:8] == PNG


def test_the_pictures_stay_readable_at_100_robots(tmp_path: Path) -> None:
    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 1, size=(30, 100, 2))
    tl = graphs_of(tuple(str(k) for k in range(100)), pos, 0.18, PERIOD_S)
    out = plot.draw_snapshots(tl, "100 robots", tmp_path / "s.png")
    assert out is not None and out.read_bytes()[:8] == PNG
    fig = plot.snapshots_figure(tl, "100 robots")
    try:  # no robot labels at 100 robots (one text per panel: none)
        assert all(len(ax.texts) == 0 for ax in fig.axes)
    finally:
        import matplotlib.pyplot as plt

        plt.close(fig)


def test_the_paths_picture_has_a_path_a_start_and_a_goal_per_robot(tmp_path: Path) -> None:
    """A team that acts' paths.png: one line per robot, its start and goal markers, the last
    round's links but those of a killed robot, and the killed robot's end in red."""
    import matplotlib.pyplot as plt

    tl = synthetic()  # d is split off in round 4 only: c-d is a link of the last round
    goals = tl.positions[-1] + 0.5
    fig = plot.paths_figure(tl, goals, "paths", killed=("d",))
    try:
        lines = fig.axes[0].get_lines()
        links = [ln for ln in lines if ln.get_color() == "0.8"]
        assert len(links) == len(tl.links[-1]) - 1  # c-d is the killed robot's: left out
        paths = [ln for ln in lines if len(ln.get_xdata()) == tl.rounds]
        assert len(paths) == len(IDS)
        assert sum(ln.get_marker() == "x" and ln.get_color() == "red" for ln in lines) == 1
    finally:
        plt.close(fig)
    out = plot.draw_paths(tl, goals, "paths", tmp_path / "paths.png")
    assert out is not None and out.read_bytes()[:8] == PNG
