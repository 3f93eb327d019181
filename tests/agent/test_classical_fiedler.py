"""The classical estimator on a weighted Laplacian (agent/classical.py): the batch form equals
the robots' step function with link weights, no weights is the unweighted run, and the
Fiedler component is the exact unit Fiedler vector on a small fixed graph."""

from __future__ import annotations

import numpy as np
import pytest

from agent.classical import PowerIteration, start_value
from agent.graphs import fiedler
from agent.simulate import Heard

EDGES = [(0, 1, 1.0), (1, 2, 0.8), (2, 3, 0.3), (3, 4, 1.0), (4, 5, 0.6), (0, 2, 0.5), (3, 5, 0.9)]


def _weighted() -> np.ndarray:
    w = np.zeros((6, 6))
    for i, j, v in EDGES:
        w[i, j] = w[j, i] = v
    return w


def _robots(algo: PowerIteration, w: np.ndarray, heard: Heard, seed: int) -> tuple:
    """Robot by robot with `PowerIteration.step` and this round's weights of the used links."""
    ids, n = heard.ids, len(heard.ids)
    robots = [PowerIteration(algo.steps, algo.team_size) for _ in range(n)]
    h = [algo.initial_state(float((w[k] > 0).sum()), seed, ids[k]) for k in range(n)]
    for t in range(algo.steps):
        mask = heard.mask(t)
        new = []
        for i in range(n):
            got = {ids[j]: h[j] for j in range(n) if mask[i, j]}
            absent = [ids[j] for j in range(n) if w[i, j] > 0 and not mask[i, j]]
            links = {ids[j]: float(w[i, j]) for j in range(n) if w[i, j] > 0}
            new.append(robots[i].step(h[i], got, absent, weights=links))
        h = new
    est = np.array([algo.estimate_local(x) for x in h])
    comp = np.array([robots[k].fiedler(h[k]) for k in range(n)], dtype=np.float64)
    return est, comp


@pytest.mark.parametrize("drop_p", [0.0, 0.2], ids=["clean", "drop"])
def test_the_weighted_batch_form_equals_the_robots_step_function(drop_p) -> None:
    w = _weighted()
    ids = tuple(str(i) for i in range(6))
    algo = PowerIteration(60, team_size=6)
    heard = Heard(ids, (w > 0).astype(float), seed=3, drop_p=drop_p)
    starts = [start_value(3, r) for r in ids]
    est, comp = algo.run_graph(w, starts, heard=heard.mask, fiedler=True)
    r_est, r_comp = _robots(algo, w, heard, 3)
    np.testing.assert_allclose(est, r_est, rtol=0, atol=1e-12)
    np.testing.assert_allclose(comp, r_comp, rtol=0, atol=1e-12)
    unweighted = algo.run_graph((w > 0).astype(float), starts, heard=heard.mask)
    assert np.max(np.abs(unweighted - est)) > 1e-3  # the weights are used


def test_the_fiedler_component_is_the_exact_unit_fiedler_vector() -> None:
    w = _weighted()
    lam2, v = fiedler(w)
    starts = [start_value(0, str(i)) for i in range(6)]
    est, comp = PowerIteration(200, team_size=6).run_graph(w, starts, fiedler=True)
    np.testing.assert_allclose(est, lam2, rtol=1e-6)
    sign = np.sign(comp @ v)
    assert np.linalg.norm(sign * comp - v) < 0.01  # deflated (sums to 0) and unit norm
    assert abs(comp.sum()) < 0.01 and abs(np.linalg.norm(comp) - 1.0) < 0.01


def test_no_weights_is_every_weight_one_bit_for_bit() -> None:
    algo, ones = PowerIteration(10, team_size=3), PowerIteration(10, team_size=3)
    ones.weights = {"b": 1.0, "c": 1.0}
    h = algo.initial_state(2.0, 0, "a")
    nb = {r: algo.initial_state(2.0, 0, r) for r in "bc"}
    for _ in range(5):
        a, b = algo.step(h, nb), ones.step(h, nb)
        assert np.array_equal(a, b)
        h = a
    half = PowerIteration(10, team_size=3).step(h, nb, weights={"b": 0.5, "c": 1.0})
    assert not np.array_equal(half, h) and not np.array_equal(half, algo.step(h, nb))


def test_fiedler_is_none_before_an_estimate_and_weights_are_checked() -> None:
    algo = PowerIteration(10, team_size=2)
    h = algo.initial_state(1.0, 0, "a")
    assert algo.fiedler(h) is None
    with pytest.raises(ValueError, match="no link weight"):
        algo.step(h, {"b": algo.initial_state(1.0, 0, "b")}, weights={})
    with pytest.raises(ValueError, match="not in"):
        algo.step(h, {"b": algo.initial_state(1.0, 0, "b")}, weights={"b": 1.5})
