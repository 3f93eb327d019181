"""The proven upper bound on lambda_2 from hop levels and degrees (agent/bounds.py)."""

from __future__ import annotations

import numpy as np
import pytest

from agent import bounds, formations
from agent.graphs import lambda2


def _path(n: int) -> np.ndarray:
    adj = np.zeros((n, n), dtype=bool)
    i = np.arange(n - 1)
    adj[i, i + 1] = adj[i + 1, i] = True
    return adj


@pytest.mark.parametrize("family", formations.FAMILIES)
def test_the_bound_holds_on_every_family(family: str) -> None:
    """A bound, never below lambda_2, on 12 graphs of each family at 5-60 robots (the
    degree-mass limit on the links between levels is what keeps it one)."""
    rng = np.random.default_rng([11, formations.FAMILIES.index(family)])
    for n in (5, 9, 17, 33, 60):
        for _ in range(12 if n < 60 else 3):
            adj = formations.draw(family, n, rng)[0]
            lam = lambda2(adj.astype(np.float64))
            assert bounds.team_bound(adj) >= lam - 1e-9, (family, n)


def test_the_bound_is_exact_on_a_path_from_its_end() -> None:
    """From a path's end robot every level is one robot and one link joins two levels: the
    level path is the path itself."""
    for n in (2, 3, 10, 40):
        adj = _path(n)
        lam = lambda2(adj.astype(np.float64))
        end = bounds.level_bound(bounds.hop_distances(adj)[0], adj.sum(axis=1))
        assert end == pytest.approx(lam, rel=1e-9)
        assert bounds.team_bound(adj) == pytest.approx(lam, rel=1e-9)


def test_a_waist_of_one_robot_gives_the_cut_its_one_link() -> None:
    """Two 6-cliques joined through one robot: from a far robot the level at the waist is one
    robot whose other neighbours are all one level on, so the bound counts one link there
    (not the waist's whole degree) and stays below the bound that degree would give."""
    n = 13
    adj = np.zeros((n, n), dtype=bool)
    for block in (range(0, 6), range(7, 13)):
        for i in block:
            for j in block:
                adj[i, j] = i != j
    adj[5, 6] = adj[6, 5] = adj[6, 7] = adj[7, 6] = True
    lam = lambda2(adj.astype(np.float64))
    bound = bounds.team_bound(adj)
    assert lam <= bound < 0.5  # a clique-sized bound would be about 6


def test_hop_distances_are_breadth_first() -> None:
    adj = _path(5)
    adj[0, 4] = adj[4, 0] = True  # a ring of 5
    d = bounds.hop_distances(adj)
    assert d[0].tolist() == [0, 1, 2, 2, 1]
    assert (d == d.T).all()
    two = np.zeros((4, 4), dtype=bool)
    two[0, 1] = two[1, 0] = two[2, 3] = two[3, 2] = True
    assert bounds.hop_distances(two)[0].tolist() == [0, 1, -1, -1]


def test_no_bound_from_distances_that_are_no_levels() -> None:
    deg = np.array([1, 2, 1])
    assert bounds.level_bound(np.array([0, 1, 3]), deg) == float("inf")  # level 2 empty
    assert bounds.level_bound(np.array([0, 0, 1]), deg) == float("inf")  # two at 0


def test_no_bound_for_one_robot_or_a_disconnected_team() -> None:
    assert bounds.team_bound(np.zeros((1, 1), dtype=bool)) == float("inf")
    two = np.zeros((4, 4), dtype=bool)
    two[0, 1] = two[1, 0] = two[2, 3] = two[3, 2] = True
    assert bounds.team_bound(two) == float("inf")


def test_an_interval_is_cut_at_the_bound_only_where_the_bound_falls_inside_it() -> None:
    assert bounds.cut((0.1, 0.3), 0.2) == (0.1, 0.2)
    assert bounds.cut((0.1, 0.3), 0.5) == (0.1, 0.3)
    assert bounds.cut((0.3, 0.4), 0.2) == (0.3, 0.4)  # wholly above: nothing left to cut to
