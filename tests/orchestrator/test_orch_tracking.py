"""A moving run scored round by round (orchestrator/results/tracking.py), without processes:
what a robot holds in each round, the truth over the robots still running, the rounds that
have settled, the median's error (absolute while the team is disconnected), the agreed value
and the statistics the summary and the report give."""

from __future__ import annotations

import numpy as np
import pytest

from agent.graphs import laplacian_lambda2
from agent.world import graphs_of
from orchestrator.results import tracking
from orchestrator.results.report import LogStats

IDS = ("a", "b", "c")
# a, b, c on a line 1 apart (range 1.5: a-b, b-c), then c drifts away (round 3 on)
POS = np.array([[[0, 0], [1, 0], [2, 0]]] * 3 + [[[0, 0], [1, 0], [9, 0]]] * 3, dtype=float)


def stats(estimates: dict[int, float], completed: int = 6, partial=(), agreed=None) -> LogStats:
    s = LogStats(rounds_completed=completed, estimates=dict(estimates), partial=set(partial))
    s.agreed = dict(agreed or {})
    return s


def test_a_robot_holds_its_last_answer_not_a_partial_one_and_nothing_after_its_log() -> None:
    s = stats({0: 5.0, 1: 2.0, 2: 3.0}, completed=4, partial={0, 2}, agreed={3: 2.5})
    assert tracking.held(s, 6) == [None, 2.0, 2.0, 2.5, None, None]


def test_the_timeline_scores_the_median_against_each_rounds_truth() -> None:
    tl = graphs_of(IDS, POS, 1.5, 0.5)
    line = laplacian_lambda2(IDS, (("a", "b"), ("b", "c")))
    est = {"a": {t: line for t in range(6)}, "b": {t: line for t in range(6)}}
    est["c"] = {0: 2 * line, 1: line, 2: line, 3: 0.0, 4: 0.0, 5: 0.0}
    rows = tracking.timeline(tl, {r: stats(e) for r, e in est.items()}, {}, (0.5, 1.5))
    assert rows.lambda2[:3] == pytest.approx([line] * 3) and rows.lambda2[3:] == (0, 0, 0)
    assert rows.connected == (True, True, True, False, False, False)
    assert rows.links == (2, 2, 2, 1, 1, 1) and rows.t_s == (0, 0.5, 1, 1.5, 2, 2.5)
    # D = 2 on the line: settled from its third round; D = 1 after the change at round 3
    assert rows.settled == (False, False, True, False, True, True)
    assert rows.median == pytest.approx([line, line, line, line, line, line])
    assert rows.agreed[0] is None and rows.agreed[1] == pytest.approx(line)
    assert rows.agreed[3] is None  # c says 0, a and b still the line
    assert rows.error[:3] == pytest.approx([0, 0, 0]) and rows.error[3] == pytest.approx(line)
    assert rows.lo == (None,) * 5 + (0.5,) and rows.hi[-1] == 1.5
    track = tracking.tracking(tl, rows)
    assert (track.connected_rounds, track.disconnected_rounds, track.settled_rounds) == (3, 3, 1)
    assert track.changes == 1 and track.scored_rounds == 6 and track.within_10pct == 1.0
    assert track.disconnected_abs_error.median == pytest.approx(line)
    assert track.rel_error.max == pytest.approx(0.0) and track.agreed_rel_error.median == 0.0


def test_a_killed_robot_leaves_the_truth_from_the_first_round_it_did_not_complete() -> None:
    tl = graphs_of(IDS, POS[:3], 1.5, 0.5)
    logs = {"a": stats({0: 1.0, 1: 1.0, 2: 2.0}), "b": stats({0: 1.0, 1: 1.0, 2: 2.0})}
    logs["c"] = stats({0: 1.0}, completed=1)
    rows = tracking.timeline(tl, logs, {"c": 1})
    assert rows.lambda2[0] == pytest.approx(1.0) and rows.lambda2[1:] == pytest.approx([2, 2])
    assert rows.robots == (3, 2, 2) and rows.error[2] == pytest.approx(0.0)
