"""The flood estimator over real processes: every robot exact (1e-9) at the round the batch
form says, after a kill each group its own lambda_2, under drops still exact; the summary's
traffic, scoring and warnings."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from agent import flood
from agent.simulate import Heard
from orchestrator.faults import parse_flag
from orchestrator.generate import grid, random_geometric
from orchestrator.options import AUTO
from orchestrator.results import report
from orchestrator.testing import TeamFactory
from orchestrator.topology import Topology

FLOOD = {"estimator": "flood", "weights": AUTO}


def exact(topo: Topology) -> float:
    a = topo.adjacency()
    return float(np.sort(scipy.linalg.eigvalsh(np.diag(a.sum(1)) - a))[1])


def finals(summary: dict) -> dict[str, dict]:
    out = {}
    for rid, r in summary["robots"].items():
        lines = Path(r["log"]).read_text().splitlines()
        out[rid] = next(json.loads(ln) for ln in reversed(lines) if '"final"' in ln)
    return out


def test_a_real_team_is_exact_where_the_batch_form_says(team: TeamFactory) -> None:
    topo = grid(3, 4)
    summary = team(topo, picture=False, **FLOOD).run()
    assert summary.ok, summary["status"]
    assert summary["estimator"]["name"] == "flood" and summary["weights"] is None
    want = flood.simulate(list(topo.ids), topo.adjacency(), 128)
    lam = exact(topo)
    logs = finals(summary)
    for rid, r in summary.robots.items():
        assert r["estimate"] == pytest.approx(lam, abs=1e-9), rid
        assert r["closed"] is True and r["exact_round"] == want[rid].exact_round, rid
        assert r["rounds_completed"] == want[rid].rounds, rid
        assert logs[rid]["component"] == sorted(topo.ids)
        t = r["traffic"]  # the robot's own count: its rounds' messages and the final one
        assert t["sent_msgs"] == r["rounds_completed"] + 1
        assert 0 < t["msg_bytes_median"] <= t["msg_bytes_max"] < 2000
    traffic = summary["traffic"]
    assert traffic["team"]["sent_msgs"] == sum(
        r["traffic"]["sent_msgs"] for r in summary.robots.values()
    )
    assert traffic["team"]["recv_bytes"] > 0 and summary["warnings"] == []
    assert summary["rel_error"]["max"] < 1e-9
    text = report.format_report(summary)
    assert "estimator flood" in text and "traffic: " in text and "rel_err" in text


def test_after_a_kill_each_group_is_exact_and_scored_against_itself(team: TeamFactory) -> None:
    topo = grid(2, 5)  # a ladder: killing robot 2 (top middle) keeps it whole, robot 7 too
    topo = Topology.build(topo.ids, [*topo.links], name="ladder")
    summary = (
        team(topo, picture=False, round_timeout_ms=1000, **FLOOD)
        .add(parse_flag("kill", "robot=2,round=2"), parse_flag("kill", "robot=7,round=3"))
        .run()
    )
    assert summary.ok, summary["status"]
    groups = summary["scored_against"]["groups"]
    assert summary["scored_against"]["why"] == "robot(s) 2, 7 lost"
    assert sorted(len(g["robots"]) for g in groups) == [4, 4]  # {0,1,5,6} and {3,4,8,9}
    for g in groups:
        sub = topo.without([r for r in topo.ids if r not in g["robots"]])
        assert g["lambda2"] == pytest.approx(exact(sub), abs=1e-12)
        for rid in g["robots"]:
            r = summary.robots[rid]
            assert r["truth"] == g["lambda2"] and abs(r["error"]) <= 1e-9, rid
            assert r["closed"] is True
    assert [w["kind"] for w in summary["warnings"]] == ["split"]
    heard = Heard(topo.ids, topo.adjacency(), killed={"2": 2, "7": 3})
    want = flood.simulate(list(topo.ids), topo.adjacency(), 128, heard, killed={"2": 2, "7": 3})
    for rid, o in want.items():
        assert summary.robots[rid]["estimate"] == pytest.approx(o.estimate, abs=1e-9)


def test_under_drops_every_robot_is_still_exact(team: TeamFactory) -> None:
    topo = random_geometric(12, 0.45, seed=8)
    summary = (
        team(topo, picture=False, seed=3, **FLOOD).add(parse_flag("drop", "robot=*,p=0.25")).run()
    )
    assert summary.ok, summary["status"]
    assert summary["dropped"].get("injected", 0) > 0
    lam = exact(topo)
    for rid, r in summary.robots.items():
        assert r["estimate"] == pytest.approx(lam, abs=1e-9) and r["closed"] is True, rid
