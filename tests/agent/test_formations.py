"""Random robot formations (agent/formations.py): connected, seeded, of the asked size."""

from __future__ import annotations

import numpy as np
import pytest

from agent import formations


@pytest.mark.parametrize("family", formations.FAMILIES)
def test_every_draw_is_a_connected_team_of_the_asked_size(family: str) -> None:
    rng = np.random.default_rng(11)
    for n in (3, 4, 9, 30, 100):
        for _ in range(5):
            adj, pos = formations.draw(family, n, rng)
            assert adj.dtype == bool and (adj == adj.T).all() and not adj.diagonal().any()
            assert formations.connected(adj) and pos.shape == (len(adj), 2)
            assert len(adj) == n, (family, n)


@pytest.mark.parametrize("family", formations.FAMILIES)
def test_a_family_is_many_graphs_and_the_same_seed_gives_the_same_ones(family: str) -> None:
    draws = [formations.draw(family, 20, np.random.default_rng(3))[0] for _ in range(2)]
    assert (draws[0] == draws[1]).all()
    rng = np.random.default_rng(4)
    keys = {formations.draw(family, 20, rng)[0].tobytes() for _ in range(12)}
    assert len(keys) > 1, family  # not one graph per size


def test_connected_tells_a_split_team() -> None:
    adj = np.zeros((4, 4), dtype=bool)
    adj[0, 1] = adj[1, 0] = adj[2, 3] = adj[3, 2] = True
    assert not formations.connected(adj)
    adj[1, 2] = adj[2, 1] = True
    assert formations.connected(adj)


def test_an_unknown_family_or_a_tiny_team_is_refused() -> None:
    with pytest.raises(ValueError, match="family must be one of"):
        formations.draw("hexagon", 10, np.random.default_rng(0))
    with pytest.raises(ValueError, match="at least 3"):
        formations.draw("ring", 2, np.random.default_rng(0))
