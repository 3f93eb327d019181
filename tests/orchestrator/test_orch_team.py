"""Fault-free teams on real processes: estimates equal the batched model, the run directory."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from agent.model import NumpyGNN
from agent.weights import load_weights
from orchestrator.generate import random_geometric, ring
from orchestrator.results.report import read_log
from orchestrator.results.summary import Summary
from orchestrator.testing import TeamFactory
from orchestrator.topology import Topology


def reference(topo: Topology, weights: Path) -> dict[str, float]:
    est = NumpyGNN(load_weights(weights)).run_graph(topo.adjacency())
    return dict(zip(topo.ids, np.atleast_1d(est).tolist(), strict=True))


def assert_matches_reference(summary: Summary, topo: Topology, weights: Path) -> None:
    """Every robot heard every neighbour and has the batched model's estimate (1e-6)."""
    want = reference(topo, weights)
    for rid, r in summary.robots.items():
        assert r["missing"] == 0, f"robot {rid} missed states"
        assert r["estimate"] == pytest.approx(want[rid], abs=1e-6), rid


def test_fault_free_run_matches_the_batched_model_and_fills_the_run_dir(
    team: TeamFactory, weights4: Path
) -> None:
    topo = ring(8)
    summary = team(topo).run()
    assert summary.ok and summary.exit_status == 0 and summary.lost == []
    assert_matches_reference(summary, topo, weights4)
    truth = topo.lambda2()
    for r in summary.robots.values():
        assert r["status"] == "done" and r["rounds_completed"] == 4
        assert r["error"] == pytest.approx(r["estimate"] - truth)
    assert summary["true_lambda2"] == pytest.approx(truth)
    errors = [abs(e - truth) for e in summary.estimates.values() if e is not None]
    assert summary["mae"] == pytest.approx(np.mean(errors))
    assert summary["paper_l1"] == pytest.approx(summary["mae"] / 2)
    d = summary.run_dir
    assert json.loads((d / "summary.json").read_text())["run_id"] == summary["run_id"]
    assert json.loads((d / "topology.json").read_text())["links"] == [list(lk) for lk in topo.links]
    assert json.loads((d / "faults.json").read_text())["faults"] == []
    for rid in topo.ids:
        kinds = [rec["type"] for rec in read_log(d / "robots" / f"{rid}.jsonl")]
        assert kinds[0] == "start" and kinds.count("round") == 4 and kinds[-1] == "final"
    assert summary["picture"] and Path(summary["picture"]).stat().st_size > 1000
    assert summary["leftover_pids"] == []
    t = summary["timings"]
    assert t["ready_s"] > 0 and t["round_median_ms"] > 0 and t["rss_mb_max"] > 10


def test_global_readout_is_applied_to_the_gathered_states(
    team: TeamFactory, make_weights: Callable[..., Path]
) -> None:
    w = make_weights(2, "global")
    topo = random_geometric(7, 0.6, seed=2)
    summary = team(topo, weights=w, picture=False).run()
    assert summary.ok
    team_estimate = summary["team_estimate"]
    assert all(e == team_estimate for e in summary.estimates.values())
    assert all(r["missing"] == 0 for r in summary.robots.values())
    assert team_estimate == pytest.approx(reference(topo, w)["0"], abs=1e-6)


def test_a_fault_at_round_r_lands_at_round_r_at_a_set_period(team: TeamFactory) -> None:
    # 200 ms rounds: room for a loaded host (the run must end `ok`, no state missed)
    summary = team(ring(6), picture=False).period(200).kill(2, at_round=2).run()
    assert summary.ok and summary.lost == ["2"]
    killed = summary.robot(2)
    assert killed["status"] == "killed" and killed["rounds_completed"] == 2
    records = read_log(Path(killed["log"]))
    assert records[-1] == {**records[-1], "type": "fault", "fault": "exit", "round": 2}
    recs = read_log(Path(summary.robot(0)["log"]))
    go = next(r["time"] for r in recs if r["type"] == "go")
    ends = [r["time"] for r in recs if r["type"] == "round"]
    assert len(ends) == 4 and ends[-1] - go >= 3 * 0.200  # round 3 starts 3 periods after go
    fired = summary["faults"][0]["fired"]
    assert [(e["robot"], e["round"]) for e in fired] == [("2", 2)]
