"""The classical estimator over real processes: a team of agents (--estimator classical) gives
the batch form's estimates, round by round, with and without reproducible faults."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.classical import PowerIteration, start_value
from agent.simulate import Heard, classical_run
from orchestrator.faults import parse_flag
from orchestrator.generate import grid, random_geometric
from orchestrator.options import AUTO
from orchestrator.results import report
from orchestrator.testing import TeamFactory

CLASSICAL = {"estimator": "classical", "weights": AUTO}


def _round_estimates(log: str) -> dict[int, float]:
    out = {}
    for line in Path(log).read_text().splitlines():
        rec = json.loads(line)
        if rec.get("type") == "round" and "estimate" in rec:
            out[rec["round"]] = rec["estimate"]
    return out


def test_a_real_team_gives_the_batch_estimates_every_round(team: TeamFactory) -> None:
    topo = grid(3, 3)
    summary = team(topo, picture=False, rounds=40, seed=7, agree_rounds=20, **CLASSICAL).run()
    assert summary.ok, summary["status"]
    assert summary["estimator"] == {"name": "classical", "readout": "local", "steps": 40}
    assert summary["weights"] is None
    starts = [start_value(7, r) for r in topo.ids]
    final, hist = PowerIteration(40, team_size=9).run_graph(topo.adjacency(), starts, history=True)
    for k, rid in enumerate(topo.ids):
        robot = summary.robots[rid]
        assert robot["estimate"] == pytest.approx(final[k], abs=1e-9), rid
        logged = _round_estimates(robot["log"])
        assert sorted(logged) == list(range(2, 40)), rid  # one estimate per round from 2 on
        for t, value in logged.items():
            assert value == pytest.approx(hist[t, k], abs=1e-9), (rid, t)
        assert "--estimator classical" in " ".join(robot["command"])
        assert "--weights" not in robot["command"]
    rows = summary["by_round"]  # error against rounds, from the logs
    assert rows["round"] == list(range(2, 40)) and set(rows["robots"]) == {9}
    want = np.abs(hist[2:] - topo.lambda2()).mean(axis=1)
    np.testing.assert_allclose(rows["mae"], want, atol=1e-9)
    assert "MAE by round: 2: " in report.format_report(summary)
    agreed = {r["agreed"] for r in summary.robots.values()}
    assert len(agreed) == 1
    assert agreed.pop() == pytest.approx(float(np.mean(final)), abs=1e-9)
    assert abs(final.mean() - topo.lambda2()) < 0.01  # 40 rounds suffice on a 3x3 grid


def test_a_real_team_under_drops_and_a_kill_equals_the_batch_form(team: TeamFactory) -> None:
    topo = random_geometric(8, 0.55, seed=3)
    a, b = topo.links[0]
    victim = next(r for r in topo.ids if r not in (a, b) and len(topo.neighbors(r)) >= 2)
    if not topo.without([victim]).is_connected():
        victim = next(r for r in topo.ids if r not in (a, b) and topo.without([r]).is_connected())
    faults = [
        parse_flag("drop", f"link={a}:{b},p=0.4"),
        parse_flag("kill", f"robot={victim},round=12"),
    ]
    summary = (
        team(topo, picture=False, rounds=30, seed=5, round_timeout_ms=1000, **CLASSICAL)
        .add(*faults)
        .run()
    )
    heard = Heard(
        topo.ids,
        topo.adjacency(),
        seed=5,
        drop_pairs={(a, b): 0.4, (b, a): 0.4},
        killed={victim: 12},
    )
    want = classical_run(
        PowerIteration(30, team_size=8), heard, [start_value(5, r) for r in topo.ids]
    )
    injected = sum(r["dropped"].get("injected", 0) for r in summary.robots.values())
    assert injected > 0  # the coins did drop states
    assert summary.robots[victim]["estimate"] is None
    for k, rid in enumerate(topo.ids):
        if rid != victim:
            assert summary.robots[rid]["estimate"] == pytest.approx(want[k], abs=1e-9), rid
