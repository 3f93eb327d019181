"""What a robot is scored against, and the run's warnings (orchestrator/results/trust.py)."""

from __future__ import annotations

from typing import Any

import pytest

from orchestrator.faults import parse_flag
from orchestrator.generate import grid, line
from orchestrator.results import trust
from orchestrator.results.report import LogStats


def test_a_fault_free_team_is_scored_against_itself() -> None:
    topo = grid(3, 3)
    groups, why = trust.groups(topo, [], [])
    assert why is None and len(groups) == 1
    assert groups[0].robots == topo.ids and groups[0].lambda2 == pytest.approx(topo.lambda2())


def test_a_kill_that_splits_the_team_scores_each_group_and_a_lone_robot_by_nothing() -> None:
    topo = line(5)  # 0-1-2-3-4: losing 1 leaves 0 alone and the line 2-3-4
    groups, why = trust.groups(topo, ["1"], [])
    assert why == "robot(s) 1 lost"
    assert {g.robots: round(g.lambda2, 9) for g in groups} == {("2", "3", "4"): 1.0, ("0",): 0.0}
    robots: dict[str, dict[str, Any]] = {
        r: {"estimate": 1.0, "agreed": None} for r in ("0", "2", "3", "4")
    }
    robots["1"] = {"estimate": None, "agreed": None}
    trust.score(robots, groups)
    assert robots["2"]["truth"] == pytest.approx(1.0) and robots["2"]["rel_error"] == pytest.approx(
        0
    )
    assert robots["0"]["truth"] == 0.0 and robots["0"]["rel_error"] is None  # nothing to divide by
    assert robots["1"]["truth"] is None and robots["1"]["error"] is None


def test_only_a_partition_still_on_at_the_end_cuts_links() -> None:
    topo = line(4)
    healed = parse_flag("partition", "groups=0:1/2:3,from=1,until=3")
    open_ended = parse_flag("partition", "groups=0:1/2:3,from=1")
    assert trust.groups(topo, [], [healed])[1] is None
    groups, why = trust.groups(topo, [], [open_ended])
    assert why == "1 link(s) still cut at the end"
    assert sorted(g.robots for g in groups) == [("0", "1"), ("2", "3")]
    assert all(g.lambda2 == pytest.approx(2.0) for g in groups)


def _warn(**changes: Any) -> list[dict[str, Any]]:
    args: dict[str, Any] = {
        "envelope_reasons": [],
        "robots": {
            "a": {"agreed": 0.5, "rounds_completed": 12},
            "b": {"agreed": 0.5, "rounds_completed": 12},
        },
        "finals": {"a": {"status": "done"}, "b": {"status": "done"}},
        "waited": 100,
        "late": 0,
        "faults": [],
        "estimator": "gnn",
        "steps": 8,
        "team_size": 2,
    }
    args.update(changes)
    return trust.warnings(**args)


def test_a_clean_run_has_no_warning() -> None:
    assert _warn() == []


def test_agreed_values_that_differ_name_the_odd_robots() -> None:
    robots = {r: {"agreed": 0.5, "rounds_completed": 12} for r in "abcd"}
    robots["c"]["agreed"] = 0.5 + 2e-9
    (w,) = _warn(robots=robots, faults=[parse_flag("stall", "robot=c,round=1,ms=10")])
    assert w["kind"] == "agreement" and w["robots"] == ["c"] and "stall" in w["message"]
    robots["c"]["agreed"] = 0.5 + 5e-10  # within 1e-9: the agreement is exact
    assert _warn(robots=robots) == []


def test_a_team_wider_than_t_is_no_warning_of_its_own() -> None:
    """The general model handles teams wider than its T (docs/trust.md): the hop coverage
    goes into the error bars, not into a warning that would fire on good answers."""
    finals = {"a": {"status": "done", "hops": [2, 5]}, "b": {"status": "done", "hops": [2, 6]}}
    assert _warn(finals=finals, team_size=6, steps=2) == []


def test_flood_warnings_say_what_is_not_closed_and_that_the_team_split() -> None:
    finals = {
        "a": {"status": "done", "closed": True, "component": ["a", "b"]},
        "b": {"status": "done", "closed": False, "component": ["a", "b"]},
        "c": {"status": "done", "closed": True, "component": ["c"]},
    }
    robots = {r: {"agreed": None, "rounds_completed": 5} for r in finals}
    kinds = {w["kind"]: w for w in _warn(finals=finals, robots=robots, estimator="flood")}
    assert set(kinds) == {"not-closed", "split"} and kinds["not-closed"]["robots"] == ["b"]
    assert "sizes 2, 1" in kinds["split"]["message"]
    # the same robots with other links: some stopped before a link's loss reached them
    same = {r: {"status": "done", "closed": True, "component": ["a", "b", "c"], "links": 3}
            for r in "abc"}  # fmt: skip
    assert _warn(finals=same, robots=robots, estimator="flood") == []
    same["c"]["links"] = 2
    (w,) = _warn(finals=same, robots=robots, estimator="flood")
    assert w["kind"] == "split"


def test_late_states_above_one_percent_are_a_warning() -> None:
    assert _warn(waited=1000, late=10) == []
    (w,) = _warn(waited=1000, late=11)
    assert w["kind"] == "late" and "11 of 1000" in w["message"]


def test_a_wide_error_bar_is_a_warning_naming_whose_bar_it_is() -> None:
    assert _warn(intervals={"agreed_rel_halfwidth": 0.25}) == []  # at the bound: none
    (w,) = _warn(intervals={"agreed_rel_halfwidth": 0.3, "local_rel_halfwidth_median": 0.1})
    assert w["kind"] == "interval" and w["robots"] == []
    assert "the agreed estimate's error bar is wide: +/- 30 % (the bound is 25 %)" in w["message"]
    # without an agreed bar, the robots' own (median) decides; with one, the agreed one does
    (w,) = _warn(intervals={"agreed_rel_halfwidth": None, "local_rel_halfwidth_median": 0.4})
    assert "the robots' own estimates' (median) error bar is wide: +/- 40 %" in w["message"]
    assert _warn(intervals={"agreed_rel_halfwidth": 0.1, "local_rel_halfwidth_median": 0.9}) == []


def test_warnings_come_in_the_documented_order() -> None:
    """period, envelope, interval, agreement, not-closed, split, then missed or else late."""
    robots = {r: {"agreed": 0.5} for r in "abc"}
    robots["c"]["agreed"] = 0.6
    finals = {
        "a": {"status": "done", "closed": False, "component": ["a", "b"]},
        "b": {"status": "done", "closed": True, "component": ["a"]},
        "c": {"status": "killed"},
    }
    args: dict[str, Any] = {
        "period": "a short period",
        "envelope_reasons": ["50 robots"],
        "intervals": {"agreed_rel_halfwidth": 0.5},
        "robots": robots,
        "finals": finals,
        "estimator": "flood",
        "waited": 1000,
        "late": 50,
    }
    kinds = [w["kind"] for w in _warn(**args)]
    assert kinds == ["period", "envelope", "interval", "agreement", "not-closed", "split", "late"]
    kinds = [w["kind"] for w in _warn(**args, missed=trust.Missed(50, 2))]
    assert kinds[-1] == "missed" and "late" not in kinds
    assert [w["kind"] for w in _warn(**{**args, "estimator": "gnn"})][3:] == ["agreement", "late"]


def test_an_agreed_estimate_above_its_proven_bound_is_a_warning() -> None:
    """Above (1 + BOUND_MARGIN) x the group's upper bound: a `bound` warning naming the robots
    and the least excess; at the margin, for the flood, or without a bound: none. Every
    group's bound holds its lambda_2 (agent/bounds.py)."""
    topo = line(6)
    (group,), _ = trust.groups(topo, [], [])
    assert group.upper_bound == pytest.approx(group.lambda2, rel=1e-9)  # exact on a path
    ub = group.upper_bound
    robots = {rid: {"agreed": 1.5 * ub} for rid in topo.ids}
    robots["0"] = {"agreed": None}  # no agreed value: not named
    (w,) = _warn(robots=robots, scored=[group])
    assert w["kind"] == "bound" and w["robots"] == ["1", "2", "3", "4", "5"]
    assert "at least 50 % too high" in w["message"]
    at_margin = {rid: {"agreed": (1 + trust.BOUND_MARGIN) * ub} for rid in topo.ids}
    assert _warn(robots=at_margin, scored=[group]) == []
    assert _warn(robots=robots, scored=[group], estimator="flood") == []
    assert _warn(robots=robots, scored=[trust.Group(group.robots, group.lambda2)]) == []
    groups, _ = trust.groups(grid(3, 4), ["5"], [])
    assert all(g.upper_bound is None or g.upper_bound >= g.lambda2 - 1e-9 for g in groups)


def test_the_envelope_is_a_warning_of_its_own() -> None:
    (w,) = _warn(envelope_reasons=["50 robots, trained on 9-11"])
    assert w["kind"] == "envelope" and "50 robots" in w["message"]


def test_spread_stats_over_robots() -> None:
    stats = trust.spread_stats([0.1, None, 0.3, 0.2])
    assert stats["median"] == pytest.approx(0.2) and stats["max"] == pytest.approx(0.3)
    assert trust.spread_stats([None]) == {"median": None, "p90": None, "max": None}


def test_a_calibrated_model_gives_every_robot_and_the_agreement_an_interval(
    team: Any, make_weights: Any, tmp_path: Any
) -> None:
    """Real processes: the final records' intervals are the calibration applied to what the
    robots know after the agreement (team size, the degrees it gathered, the robot's hop
    coverage), the same agreed interval at every robot, and the summary says whether each
    holds the truth."""
    import math

    import numpy as np

    from agent.interval import Calibration
    from agent.model import NumpyGNN
    from agent.weights import load_weights, write_weights
    from orchestrator.generate import random_geometric

    base = load_weights(make_weights(3, features=("one", "degree", "log_size"), output="log"))
    # one size bin edge (8), one spread edge (0.3), one share edge (0.5): each cell its own
    lo = [[[-0.01 * (1 + i + 2 * j + 4 * k) for k in range(2)] for j in range(2)] for i in range(2)]
    cal = Calibration.from_dict(
        {
            "level": 0.9,
            "size_edges": [8],
            "cv_edges": [0.3],
            "low_edges": [0.5],
            "agreed_lo": lo,
            "agreed_hi": [[[-x for x in r] for r in m] for m in lo],
            "local_lo": [[[[3 * x, 3 * x] for x in r] for r in m] for m in lo],
            "local_hi": [[[[-3 * x, -3 * x] for x in r] for r in m] for m in lo],
            "calibrated_on": {"test": True},
            # one calibration graph in every shape cell, two needed: every shape is unseen
            "shape": {
                "cycle_edges": [0.5],
                "leaf_edges": [0.5],
                "counts": [[[1, 1]] * 2] * 2,
                "min_count": 2,
            },
        }
    )
    path = write_weights(tmp_path / "cal.l2w", base.config, base.tensors, {}, None, cal)
    topo = random_geometric(9, 0.55, seed=5)
    summary = team(topo, picture=False, weights=path, agree_rounds=20).run()
    assert summary.ok
    model = NumpyGNN(load_weights(path))
    h = model.final_states(topo.adjacency())
    readouts = np.asarray(model.agree_value(h))  # what each robot puts into the agreement
    local = model.run_graph(topo.adjacency())  # estimates
    agreed = float(model.to_estimate(np.mean(readouts)))
    deg = topo.adjacency().sum(axis=1)
    j = int(deg.std() / deg.mean() >= 0.3)
    k = int(np.mean(deg <= 2) >= 0.5)
    q = 0.01 * (1 + 1 + 2 * j + 4 * k)  # size 9: bin 1
    want_agreed = [agreed * math.exp(-q), agreed * math.exp(q)]
    for i, rid in enumerate(topo.ids):
        r = summary.robots[rid]
        assert r["agreed_interval"] == pytest.approx(want_agreed, rel=1e-9), rid
        want = [local[i] * math.exp(-3 * q), local[i] * math.exp(3 * q)]
        assert r["interval"] == pytest.approx(want, rel=1e-9), rid
        assert r["covered"] == (r["interval"][0] <= r["truth"] <= r["interval"][1])
    iv = summary["interval"]
    from agent.bounds import cut, team_bound

    # the summary's agreed interval is the robots' with its upper end cut at the proven bound
    bound = team_bound(topo.adjacency())
    want_cut = list(cut((want_agreed[0], want_agreed[1]), bound))
    assert iv["agreed"] == pytest.approx(want_cut, rel=1e-9)
    assert iv["cut_at_bound"] == (want_agreed[0] < bound < want_agreed[1])
    assert iv["agreed_rel_halfwidth"] == pytest.approx(math.sinh(q), rel=1e-9)  # before the cut
    assert iv["local_rel_halfwidth_median"] == pytest.approx(math.sinh(3 * q), rel=1e-9)
    assert summary["agreement"]["interval"] == iv["agreed"]
    assert "interval" not in [w["kind"] for w in summary["warnings"]]  # +/- 4-8 %: narrow
    # the shape check reaches the envelope warning; the group's proven bound the summary
    (env,) = [w for w in summary["warnings"] if w["kind"] == "envelope"]
    assert "is like 1 of the 4 calibration graphs of 8 or more robots" in env["message"]
    (group,) = summary["scored_against"]["groups"]
    assert group["upper_bound"] == pytest.approx(team_bound(topo.adjacency()), rel=1e-12)
    assert group["upper_bound"] >= group["lambda2"]
    # every robot proved its own bound from its agreement's hop levels: the least is the team's
    import json

    finals = [
        json.loads(p.read_text().splitlines()[-1])
        for p in sorted((summary.run_dir / "robots").glob("*.jsonl"))
    ]
    assert len(finals) == len(topo) and all(f["type"] == "final" for f in finals)
    assert min(f["upper_bound"] for f in finals) == pytest.approx(group["upper_bound"], rel=1e-12)


def test_missed_states_are_counted_only_where_no_fault_explains_them() -> None:
    stats = {"a": LogStats(late=3), "b": LogStats(late=0), "c": LogStats(late=2)}
    assert trust.missed(stats, []) == trust.Missed(5, 2)
    assert trust.missed(stats, [parse_flag("drop", "robot=*,p=0.2")]) == trust.Missed(5, 2)
    assert trust.missed(stats, [parse_flag("kill", "robot=a,round=2")]) == trust.Missed(0, 0)
    assert trust.missed({"a": LogStats(late=0)}, []) == trust.Missed(0, 0)


def test_a_missed_warning_names_the_counts_and_what_to_change() -> None:
    clocked = _warn(missed=trust.Missed(5, 2), late=5, period_ms=30.0)
    assert [w["kind"] for w in clocked] == ["missed"]  # not `late` as well
    msg = clocked[0]["message"]
    assert msg.startswith("5 of 100 states were missed by 2 of 2 robots")
    assert msg.endswith("use a longer --period-ms (60)")
    free = _warn(missed=trust.Missed(5, 2), late=5)[0]["message"]
    assert free.endswith("raise --round-timeout-ms")


def test_a_period_shorter_than_the_measured_round_is_a_warning() -> None:
    team = grid(5, 10)  # 50 robots: 4 ms each
    assert trust.round_ms_needed(50) == 200.0 and trust.round_ms_needed(2) == 10.0
    line_ = trust.period_check(team, 20.0)
    assert line_ is not None and "use --period-ms 200 or more" in line_
    assert trust.period_check(team, 200.0) is None and trust.period_check(team, 0.0) is None
    assert _warn(period="p")[0] == {"kind": "period", "message": "p", "robots": []}
