"""The graph generator: connected graphs, exact labels, seeds, cache, families."""

from __future__ import annotations

from collections import deque

import numpy as np
import pytest

import trainer.data
from trainer.data import GraphSpec, algebraic_connectivity, generate, laplacian, load_or_generate


def is_connected(adj: np.ndarray) -> bool:
    n = len(adj)
    seen, todo = {0}, deque([0])
    while todo:
        for w in np.flatnonzero(adj[todo.popleft()]):
            if int(w) not in seen:
                seen.add(int(w))
                todo.append(int(w))
    return len(seen) == n


def path(n: int) -> np.ndarray:
    a = np.zeros((n, n))
    i = np.arange(n - 1)
    a[i, i + 1] = a[i + 1, i] = 1
    return a


def cycle(n: int) -> np.ndarray:
    a = path(n)
    a[0, n - 1] = a[n - 1, 0] = 1
    return a


def star(n: int) -> np.ndarray:
    a = np.zeros((n, n))
    a[0, 1:] = a[1:, 0] = 1
    return a


def complete(n: int) -> np.ndarray:
    return np.ones((n, n)) - np.eye(n)


@pytest.mark.parametrize("n", range(3, 16))
def test_labels_match_closed_forms(n: int) -> None:
    got = algebraic_connectivity(np.stack([path(n), cycle(n), star(n), complete(n)]))
    expected = [2 * (1 - np.cos(np.pi / n)), 2 * (1 - np.cos(2 * np.pi / n)), 1.0, float(n)]
    np.testing.assert_allclose(got, expected, rtol=1e-12, atol=1e-12)


def test_disconnected_graph_has_zero_lambda2() -> None:
    a = np.zeros((4, 4))
    a[0, 1] = a[1, 0] = a[2, 3] = a[3, 2] = 1
    assert abs(float(algebraic_connectivity(a))) < 1e-12


def test_laplacian_rows_sum_to_zero() -> None:
    lap = laplacian(cycle(6))
    np.testing.assert_allclose(lap.sum(axis=1), 0)
    np.testing.assert_allclose(np.diag(lap), 2)


@pytest.mark.parametrize("family", ["rgg", "er"])
def test_generated_graphs_are_connected_simple_and_labelled(family: str) -> None:
    spec = GraphSpec(family, (4, 9, 13), 600, seed=3)
    gs = generate(spec)
    assert len(gs) == 600 and set(gs.adj) == {4, 9, 13}
    for n, adj in gs.adj.items():
        assert adj.dtype == np.uint8 and adj.shape[1:] == (n, n)
        assert (adj == adj.transpose(0, 2, 1)).all(), "undirected"
        assert not adj[:, np.arange(n), np.arange(n)].any(), "no self-loops"
        assert all(is_connected(a) for a in adj)
        lam = gs.lam2[n]
        assert lam.dtype == np.float64 and (lam > 1e-9).all()
        np.testing.assert_allclose(lam, np.linalg.eigvalsh(laplacian(adj))[:, 1], rtol=1e-10)


def test_rgg_links_are_the_pairs_within_radio_range() -> None:
    spec = GraphSpec("rgg", (10,), 200, seed=5, radius=0.45)
    gs = generate(spec)
    pos = gs.pos[10].astype(np.float64)
    d = np.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    clear = np.abs(d - spec.radius) > 1e-5  # positions are stored as float32
    off_diag = ~np.eye(10, dtype=bool)
    linked = gs.adj[10].astype(bool)
    assert ((d < spec.radius) == linked)[clear & off_diag].all()
    assert ((pos >= 0) & (pos <= 1)).all()


def test_er_family_has_no_positions_and_its_own_parameter() -> None:
    dense = generate(GraphSpec("er", (10,), 300, seed=1, p=0.6))
    sparse = generate(GraphSpec("er", (10,), 300, seed=1, p=0.3))
    assert not dense.pos[10].any()
    assert dense.adj[10].mean() > sparse.adj[10].mean() + 0.15


def test_same_seed_same_graphs_other_seed_other_graphs() -> None:
    spec = GraphSpec("rgg", (9, 10, 11), 500, seed=7)
    a, b = generate(spec), generate(spec)
    for n in a.adj:
        np.testing.assert_array_equal(a.adj[n], b.adj[n])
        np.testing.assert_array_equal(a.lam2[n], b.lam2[n])
    c = generate(GraphSpec("rgg", (9, 10, 11), 500, seed=8))
    assert not np.array_equal(a.lam2[10][:50], c.lam2[10][:50])


def test_cache_hit_returns_the_same_arrays(tmp_path, monkeypatch) -> None:
    spec = GraphSpec("er", (6, 8), 300, seed=2)
    first = load_or_generate(spec, tmp_path)
    assert len(list(tmp_path.glob("graphs-er-300-*.npz"))) == 1

    def no_generate(*_a, **_k):
        raise AssertionError("cache missed")

    monkeypatch.setattr(trainer.data, "generate", no_generate)
    again = load_or_generate(spec, tmp_path)
    for n in first.adj:
        np.testing.assert_array_equal(first.adj[n], again.adj[n])
        np.testing.assert_array_equal(first.lam2[n], again.lam2[n])
        np.testing.assert_array_equal(first.pos[n], again.pos[n])
    other = GraphSpec("er", (6, 8), 300, seed=3)
    assert other.key() != spec.key()


@pytest.mark.parametrize("kw", [{"family": "ba"}, {"sizes": ()}, {"sizes": (1, 5)}, {"count": 0}])
def test_bad_specs_are_refused(kw) -> None:
    with pytest.raises(ValueError):
        GraphSpec(**kw)


# -- the general training distribution (issue 10): sizes 4-100, degrees, arenas, families --


@pytest.fixture(scope="module")
def mixed() -> trainer.data.GraphSet:
    spec = GraphSpec("mix", (4, 5, 6, 20, 50, 100), 180, seed=9, degree=(0.0, 14.0), aspect=4.0)
    return generate(spec)


def test_the_mixed_set_covers_sizes_families_and_arenas(mixed) -> None:
    assert sorted(mixed.adj) == [4, 5, 6, 20, 50, 100]
    env = mixed.envelope()
    assert env["sizes"] == [4, 100] and env["families"] == ["rgg", "er", "ws"]
    assert 1.5 <= env["mean_degree"][0] <= 4.0 and 12.0 <= env["mean_degree"][1] <= 20.0
    for n in mixed.adj:
        assert mixed.adj[n].shape[1:] == (n, n) and len(mixed.fam[n]) == len(mixed.lam2[n])
        for a in mixed.adj[n]:
            assert is_connected(a) and np.array_equal(a, a.T) and not a.diagonal().any()
    rgg = np.concatenate([mixed.pos[n][mixed.fam[n] == 0].reshape(-1, 2) for n in mixed.pos])
    assert rgg[:, 0].max() > 1.2 or rgg[:, 1].max() > 1.2  # elongated arenas (area 1)


def test_mixed_labels_match_an_independent_eigensolver(mixed) -> None:
    import scipy.linalg

    for n in (4, 50, 100):
        for a, lam in zip(mixed.adj[n][:10], mixed.lam2[n][:10], strict=True):
            lap = np.diag(a.sum(1)).astype(float) - a
            ref = scipy.linalg.eigh(lap, eigvals_only=True, subset_by_index=[1, 1])[0]
            assert abs(lam - ref) <= 1e-9 * max(1.0, ref)


def test_mean_degree_follows_the_drawn_range_per_family() -> None:
    """ER and WS hit the target mean degree [1.2 ln n + 1, min(14, n - 1)] closely; rgg (whose
    range is solved from the arena's geometry) within a loose band."""
    n = 60
    lo, hi = trainer.data.degree_bounds(n, (0.0, 14.0))
    assert lo == pytest.approx(1.2 * np.log(n) + 1) and hi == 14.0
    for family, slack in (("er", 1.5), ("ws", 1.01), ("rgg", 3.0)):
        gs = generate(GraphSpec(family, (n,), 150, seed=2, degree=(0.0, 14.0), aspect=3.0))
        md = gs.adj[n].sum(axis=(1, 2)) / n
        assert lo - slack <= md.min() and md.max() <= hi + slack, (family, md.min(), md.max())
        assert md.max() - md.min() > 5.0, family  # the whole range is drawn


def test_inverse_size_weight_draws_as_many_robots_of_each_size() -> None:
    spec = GraphSpec("er", (4, 40), 2000, seed=1, degree=(0.0, 14.0), size_weight="inverse")
    gs = generate(spec)
    robots = {n: n * len(gs.lam2[n]) for n in gs.lam2}
    assert 0.75 < robots[4] / robots[40] < 1.33 and len(gs.lam2[4]) > 7 * len(gs.lam2[40])


def test_batches_hold_one_size_and_a_node_budget(mixed) -> None:
    from trainer.train import TorchGraphs

    data = TorchGraphs(mixed)
    seen = 0
    for adj, y in data.batches(64, np.random.default_rng(0), batch_nodes=400):
        n = adj.shape[1]
        assert adj.shape[0] == len(y) <= max(1, 400 // n)
        seen += len(y)
    assert seen == len(mixed) and data.num_batches(64, 400) >= len(mixed) * 100 // 400 // 6


def test_one_geometric_link_rule_for_trainer_and_orchestrator() -> None:
    """agent/graphs.py geometric_links: squared distance below r squared, no self-links;
    `orchestrator random` teams re-derive from their positions with it (issue 11)."""
    from agent.graphs import geometric_links
    from orchestrator.generate import random_geometric

    rng = np.random.default_rng(5)
    pos = rng.random((3, 9, 2))
    radius = np.array([0.2, 0.4, 0.6])
    adj = geometric_links(pos, radius)
    for g in range(3):
        for i in range(9):
            for j in range(9):
                d2 = float(((pos[g, i] - pos[g, j]) ** 2).sum())
                assert adj[g, i, j] == (i != j and d2 < radius[g] ** 2)
    topo = random_geometric(12, 0.45, seed=3)
    xy = np.array([r.pos for r in topo.robots])
    np.testing.assert_array_equal(geometric_links(xy, 0.45), topo.adjacency() > 0)
