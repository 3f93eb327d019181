"""The hop profile (agent/hops.py): balls against an independent BFS, one robot's `Ball`
against the batch forms, faults included, and the readout features' definition."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import shortest_path

from agent.hops import Ball, ball_sizes, graph_features, hop_features, width
from agent.simulate import Heard
from agent.simulate import ball_sizes as simulated_sizes
from trainer.data import GraphSpec, generate


def _graphs() -> list[np.ndarray]:
    gs = generate(GraphSpec("mix", (5, 12, 30), 24, seed=11, degree=(0.0, 6.0), aspect=4.0))
    return [a for n in sorted(gs.adj) for a in gs.adj[n]]


@pytest.mark.parametrize("steps", [1, 3, 8])
def test_balls_are_the_robots_within_t_hops(steps: int) -> None:
    for adj in _graphs():
        d = shortest_path(adj, unweighted=True)
        want = np.stack([(d <= t).sum(axis=1) for t in range(1, steps + 1)], axis=-1)
        np.testing.assert_array_equal(ball_sizes(adj, steps), want)


def _robot_by_robot(adj: np.ndarray, heard: Heard, steps: int) -> np.ndarray:
    """Every robot runs its own `Ball`, hearing what ``heard`` says it hears."""
    ids = heard.ids
    balls = [Ball(ids[i], [ids[j] for j in np.flatnonzero(adj[i])]) for i in range(len(ids))]
    dead = {ids.index(r): t for r, t in heard.killed.items()}
    for t in range(steps):
        sent = [b.ids() for b in balls]
        mask = heard.mask(t)
        for i, b in enumerate(balls):
            if i in dead and t >= dead[i]:
                continue
            b.hear({ids[j]: sent[j] for j in np.flatnonzero(mask[i])})
    return np.array([b.sizes + [b.sizes[-1]] * (steps - len(b.sizes)) for b in balls])


def test_one_robots_ball_equals_the_batch_forms_with_and_without_faults() -> None:
    steps = 6
    for g, adj in enumerate(_graphs()[::4]):
        n = adj.shape[0]
        ids = tuple(str(i) for i in range(n))
        clean = Heard(ids, adj)
        np.testing.assert_array_equal(_robot_by_robot(adj, clean, steps), ball_sizes(adj, steps))
        np.testing.assert_array_equal(simulated_sizes(clean, steps), ball_sizes(adj, steps))
        faulty = Heard(ids, adj, seed=g, drop_p=0.3, killed={"1": 2}, late={"0": (1, 3)})
        got = _robot_by_robot(adj, faulty, steps)
        sim = simulated_sizes(faulty, steps)
        live = [i for i in range(n) if i != 1]
        np.testing.assert_array_equal(sim[live], got[live])
        if n > 5:  # drops make some balls smaller than the fault-free ones
            assert (sim[live] <= ball_sizes(adj, steps)[live]).all()


def test_features_follow_their_documented_definition() -> None:
    # a path 0-1-2-3: robot 0 reaches 2, 3, 4 robots within 1, 2, 3 hops (T = 4)
    adj = np.zeros((4, 4))
    for u, v in ((0, 1), (1, 2), (2, 3)):
        adj[u, v] = adj[v, u] = 1
    f = graph_features(adj, 4)
    assert f.shape == (4, width(4)) == (4, 8)
    np.testing.assert_allclose(f[0, :4], [0.5, 0.75, 1.0, 1.0])
    np.testing.assert_allclose(
        f[0, 4:], [np.log(4), np.log(1), np.log(3), np.log(0.75 + 0.5 + 0.25)]
    )
    assert f[1, 6] == pytest.approx(np.log(2))  # robot 1: eccentricity 2
    # unreached within T: ecc T + 1, and a ball never counts more than the team
    g = hop_features(np.array([[2, 3, 9]]), 5, 2.0)
    assert g[0, 2] == 1.0 and g[0, 3 + 2] == pytest.approx(np.log(3))
    h = hop_features(np.array([[2, 3]]), 10, 2.0)[0]  # T = 2, nobody reaches all of 10
    np.testing.assert_allclose(h[4:], [np.log(3), np.log(0.9 + 0.8 + 0.7)])
