"""The team estimate the robots agree on (real processes), and the training-envelope check."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.model import NumpyGNN
from agent.simulate import Heard, agreed, ball_sizes, gnn_readouts
from agent.weights import load_weights
from orchestrator import envelope
from orchestrator.faults import parse_flag
from orchestrator.formats import load_topology
from orchestrator.generate import random_geometric, ring
from orchestrator.results import report
from orchestrator.testing import TeamFactory

REPO = Path(__file__).resolve().parents[2]
PAPER = REPO / "weights" / "local-T8.l2w"


def test_a_fault_free_team_agrees_on_the_mean_readout_to_the_bit(
    team: TeamFactory, weights4: Path
) -> None:
    topo = random_geometric(9, 0.5, seed=4)
    summary = team(topo, picture=False, agree_rounds=100).run()
    assert summary.ok
    model = NumpyGNN(load_weights(weights4))
    want = float(model.to_estimate(np.mean(model.run_graph(topo.adjacency()))))
    agreed = {r["agreed"] for r in summary.robots.values()}
    assert len(agreed) == 1 and abs(agreed.pop() - want) <= 1e-9
    agreement = summary["agreement"]
    assert agreement["spread"] == 0.0 and agreement["robots"] == 9
    assert agreement["mae"] == pytest.approx(abs(want - topo.lambda2()), abs=1e-9)
    assert all(r["agreed_over"] == 9 for r in summary.robots.values())
    text = report.format_report(summary)
    assert "agreed team estimate" in text and "spread 0.00e+00" in text


def test_a_model_with_the_team_size_input_gets_it_from_the_plan(
    team: TeamFactory, make_weights
) -> None:
    """A log_size model (issue 10): every agent is told n (--team-size), and the real team
    gives the batch model's estimates, which use n = the graph's size."""
    weights = make_weights(
        3, features=("one", "degree", "log_size"), aggregation="mean", output="log"
    )
    topo = random_geometric(7, 0.55, seed=2)
    summary = team(topo, picture=False, weights=weights, agree_rounds=0).run()
    assert summary.ok
    want = NumpyGNN(load_weights(weights)).run_graph(topo.adjacency())
    for k, rid in enumerate(topo.ids):
        assert summary.robots[rid]["estimate"] == pytest.approx(want[k], abs=1e-9), rid
        assert "--team-size 7" in " ".join(summary.robots[rid]["command"])
    other = NumpyGNN(load_weights(weights)).initial_state(2.0, size=8)
    assert other[2] != NumpyGNN(load_weights(weights)).initial_state(2.0, size=7)[2]


def test_a_hop_model_team_learns_its_balls_on_the_wire_and_gives_the_batch_estimates(
    team: TeamFactory, make_weights
) -> None:
    """A model that reads hop profiles (agent/hops.py) and has a team readout: real robots
    build their balls from the ids on each other's states and agree on the mean of their
    team readouts; with a link dropping states at random and a robot killed, every surviving
    robot's local and agreed estimate equals the batch form (agent/simulate.py, the same
    coins and the same kill)."""
    weights = make_weights(
        4,
        features=("one", "degree", "log_size"),
        aggregation="mean",
        output="log",
        readout_inputs=("hops",),
        team_readout=True,
    )
    model = NumpyGNN(load_weights(weights))
    topo = random_geometric(9, 0.45, seed=6)
    a, b = topo.links[0]
    victim = next(r for r in topo.ids if r not in (a, b) and topo.without([r]).is_connected())
    faults = [
        parse_flag("drop", f"link={a}:{b},p=0.5"),
        parse_flag("kill", f"robot={victim},round=2"),
    ]
    summary = (
        team(topo, picture=False, weights=weights, seed=3, agree_rounds=50, round_timeout_ms=2000)
        .add(*faults)
        .run()
    )
    pairs = {(a, b): 0.5, (b, a): 0.5}
    heard = Heard(topo.ids, topo.adjacency(), seed=3, drop_pairs=pairs, killed={victim: 2})
    readouts, pooled = gnn_readouts(model, heard, 4)
    sizes = ball_sizes(heard, 4)
    local, team_est = model.to_estimate(readouts), agreed(pooled, heard, model.to_estimate)
    fault_free = model.run_graph(topo.adjacency())
    for k, rid in enumerate(topo.ids):
        robot = summary.robots[rid]
        if rid == victim:
            assert robot["estimate"] is None
            continue
        assert robot["estimate"] == pytest.approx(local[k], abs=1e-12), rid
        assert robot["agreed"] == pytest.approx(team_est[k], abs=1e-12), rid
        final = json.loads(Path(robot["log"]).read_text().splitlines()[-1])
        assert final["hops"] == sizes[k].tolist(), rid  # the balls it learnt on the wire
    assert any(
        abs(summary.robots[r]["estimate"] - fault_free[k]) > 1e-6
        for k, r in enumerate(topo.ids)
        if r != victim
    )  # the faults did change what the robots know


def test_agreement_can_be_turned_off(team: TeamFactory) -> None:
    summary = team(ring(5), picture=False, agree_rounds=0).run()
    assert summary.ok and summary["agreement"]["robots"] == 0
    assert all(r["agreed"] is None and r["rounds_completed"] == 4 for r in summary.robots.values())
    assert "agreed" not in report.format_report(summary).splitlines()[1]


def test_the_envelope_warning_fires_on_rgg50_with_the_paper_model() -> None:
    result = envelope.check(load_topology(REPO / "topologies" / "rgg50.json"), load_weights(PAPER))
    assert result["outside"] and any("50 robots, trained on 9-11" in r for r in result["reasons"])
    line = envelope.warning_line(result)
    assert line is not None and "\n" not in line and line.startswith("warning:")


def test_a_team_like_the_training_teams_is_inside() -> None:
    result = envelope.check(load_topology(REPO / "topologies" / "rgg10.json"), load_weights(PAPER))
    assert result == {"outside": False, "reasons": [], "trained_on": result["trained_on"]}
    assert envelope.warning_line(result) is None


def test_a_regular_team_is_outside_for_a_model_without_random_inputs() -> None:
    ring10 = load_topology(REPO / "topologies" / "ring10.json")
    reasons = envelope.check(ring10, load_weights(PAPER))["reasons"]
    assert any("2-regular" in r for r in reasons)


def test_a_hop_model_tells_regular_teams_apart_so_they_are_not_outside(make_weights) -> None:
    """The hop profile comes from the robots' ids, so it breaks the 1-WL symmetry: the cube
    and the Wagner graph (both 3-regular, 8 robots) get different hop profiles and different
    estimates from a hop model, and the envelope check does not call them outside."""
    from orchestrator.topology import Topology

    cube = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]
    wagner = [(i, (i + 1) % 8) for i in range(8)] + [(i, i + 4) for i in range(4)]
    weights = load_weights(
        make_weights(3, features=("one", "degree", "log_size"), aggregation="mean",
                     output="log", readout_inputs=("hops",))
    )  # fmt: skip
    model = NumpyGNN(weights)
    estimates = []
    for links in (cube, wagner):
        topo = Topology.build(range(8), links)
        assert set(topo.adjacency().sum(axis=1)) == {3}
        assert not any("regular" in r for r in envelope.check(topo, weights)["reasons"])
        assert any("regular" in r for r in envelope.check(topo, load_weights(PAPER))["reasons"])
        estimates.append(model.run_graph(topo.adjacency()))
    assert abs(estimates[0][0] - estimates[1][0]) > 1e-6
