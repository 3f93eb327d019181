"""The classical estimator (agent/classical.py): its batch form equals the robots' step
function, it converges on graphs with a closed-form lambda_2, and its default rounds are
enough on the shipped small teams."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.classical import DEFAULT_ROUNDS, PowerIteration, start_value
from agent.config import CLASSICAL_ROUNDS
from agent.simulate import Heard, classical_run
from orchestrator.formats import load_topology
from orchestrator.generate import random_geometric

REPO = Path(__file__).resolve().parents[2]


def _robots(algo: PowerIteration, adj: np.ndarray, heard: Heard, seed: int) -> np.ndarray:
    """The rounds robot by robot with `PowerIteration.step`, exactly as agent/runtime.py
    calls it: each robot gets a dict of the states it heard."""
    ids = heard.ids
    n = len(ids)
    robots = [PowerIteration(algo.steps, algo.team_size) for _ in range(n)]  # own memory
    h = [algo.initial_state(float(adj[k].sum()), seed, ids[k]) for k in range(n)]
    for t in range(algo.steps):
        mask = heard.mask(t)
        alive = [heard.killed.get(r, algo.steps) > t for r in ids]
        new = []
        for i in range(n):
            if not alive[i]:
                new.append(h[i])
                continue
            got = {ids[j]: h[j] for j in range(n) if mask[i, j]}
            absent = [ids[j] for j in range(n) if adj[i, j] and not mask[i, j] and alive[j]]
            new.append(robots[i].step(h[i], got, absent))
        h = new
    out = np.array([algo.estimate_local(x) for x in h])
    for r in heard.killed:
        out[ids.index(r)] = np.nan
    return out


def _graph(n: int, seed: int) -> tuple[np.ndarray, tuple[str, ...]]:
    topo = random_geometric(n, 0.5, seed=seed)
    return topo.adjacency(), topo.ids


@pytest.mark.parametrize(
    ("drop_p", "killed", "late"),
    [(0.0, {}, {}), (0.2, {}, {}), (0.1, {"3": 7}, {}), (0.0, {}, {"2": (5, 9)})],
    ids=["clean", "drop", "kill", "late"],
)
def test_the_batch_form_equals_the_robots_step_function(drop_p, killed, late) -> None:
    adj, ids = _graph(9, seed=5)
    algo = PowerIteration(40, team_size=9)
    heard = Heard(ids, adj, seed=11, drop_p=drop_p, killed=killed, late=late)
    starts = [start_value(11, r) for r in ids]
    batch = classical_run(algo, heard, starts)
    robots = _robots(algo, adj, heard, 11)
    np.testing.assert_allclose(batch, robots, rtol=0, atol=1e-12)
    assert np.isnan(batch).sum() == len(killed)
    if drop_p or late:  # the faults changed something (the coins are real)
        clean = classical_run(algo, Heard(ids, adj, seed=11), starts)
        assert np.nanmax(np.abs(clean - batch)) > 1e-6


def _closed_form() -> list[tuple[str, np.ndarray, float]]:
    out = []
    for n in (5, 8, 12):
        ring = np.zeros((n, n))
        for i in range(n):
            ring[i, (i + 1) % n] = ring[(i + 1) % n, i] = 1
        out.append((f"ring{n}", ring, 2 - 2 * np.cos(2 * np.pi / n)))
        path = np.zeros((n, n))
        for i in range(n - 1):
            path[i, i + 1] = path[i + 1, i] = 1
        out.append((f"path{n}", path, 2 - 2 * np.cos(np.pi / n)))
        out.append((f"complete{n}", np.ones((n, n)) - np.eye(n), float(n)))
        star = np.zeros((n, n))
        star[0, 1:] = star[1:, 0] = 1
        out.append((f"star{n}", star, 1.0))
    cube = np.array(
        [[1.0 if bin(i ^ j).count("1") == 1 else 0.0 for j in range(8)] for i in range(8)]
    )
    out.append(("hypercube3", cube, 2.0))
    return out


@pytest.mark.parametrize(
    ("name", "adj", "lam2"), _closed_form(), ids=lambda v: v if isinstance(v, str) else ""
)
def test_it_converges_to_the_closed_form_lambda2(name, adj, lam2) -> None:
    n = adj.shape[0]
    ids = tuple(str(i) for i in range(n))
    est = PowerIteration(3000, team_size=n).run_graph(adj, [start_value(0, r) for r in ids])
    assert np.all(est >= 0)
    np.testing.assert_allclose(est, lam2, rtol=1e-4)


@pytest.mark.parametrize("name", ["rgg10", "ring10", "grid3x3"])
def test_the_default_rounds_are_within_one_percent_on_the_shipped_small_teams(name) -> None:
    assert DEFAULT_ROUNDS == CLASSICAL_ROUNDS
    topo = load_topology(REPO / "topologies" / f"{name}.json")
    lam2 = topo.lambda2()
    for seed in range(5):
        est = PowerIteration(team_size=len(topo)).run_graph(
            topo.adjacency(), [start_value(seed, r) for r in topo.ids]
        )
        assert np.max(np.abs(est - lam2)) / lam2 < 0.01, (name, seed)


def test_estimates_come_from_round_2_on_and_are_never_negative() -> None:
    adj, ids = _graph(12, seed=1)
    final, hist = PowerIteration(30, team_size=12).run_graph(
        adj, [start_value(3, r) for r in ids], history=True
    )
    assert np.isnan(hist[:2]).all() and not np.isnan(hist[2:]).any()
    assert (hist[2:] >= 0).all() and (final >= 0).all()


def test_a_robot_that_hears_no_one_reports_zero() -> None:
    algo = PowerIteration(10)
    h = algo.initial_state(0.0, 0, "a")
    for _ in range(10):
        h = algo.step(h, {})
    assert algo.round_estimate(9, h) is None and algo.estimate_local(h) == 0.0


def test_too_few_rounds_are_refused() -> None:
    with pytest.raises(ValueError, match="at least 3 rounds"):
        PowerIteration(2)
