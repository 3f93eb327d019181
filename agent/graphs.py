"""Graph math, numpy only, in one place: the Laplacian and lambda_2 (trainer and orchestrator).

``algebraic_connectivity(adj)`` is the raw second-smallest eigenvalue of L = D - A for one
[n, n] or a batch [B, n, n] of adjacency matrices (float64, ``numpy.linalg.eigvalsh``): it is
0 up to rounding for a disconnected graph, which is how the trainer rejects those.
``lambda2(adj)`` is the value of one graph as reported: exactly 0.0 for a disconnected graph
(below ``CONNECTED_TOL``) and for fewer than two robots. ``geometric_links(pos, r)`` is the
one random-geometric link rule (the trainer's batches and ``orchestrator random`` both use
it): a link where the squared distance is below r squared, never a self-link.
``laplacian_lambda2(ids, links)`` is lambda_2 of a graph given as robot ids and links (the
flood estimator's solve, agent/flood.py, and the orchestrator's per-group truth).
``fiedler(weights)`` is lambda_2 and a unit Fiedler vector of a weighted graph ([n, n]
symmetric, zero diagonal; its Laplacian L = diag(W 1) - W: agent/radio.py `link_weight`),
``numpy.linalg.eigh``, with a fixed sign so that every robot solving the same matrix holds
the same vector.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

CONNECTED_TOL = 1e-9


def geometric_links(pos: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """Boolean adjacency [..., n, n] of robots at ``pos`` [..., n, 2]: linked where their
    squared distance is below ``radius`` squared (one radius per graph of a batch [...])."""
    p = np.asarray(pos)
    d2 = ((p[..., :, None, :] - p[..., None, :, :]) ** 2).sum(-1)
    r = np.asarray(radius, dtype=np.float64)
    adj = d2 < (r**2)[..., None, None]
    n = p.shape[-2]
    adj[..., np.arange(n), np.arange(n)] = False
    return adj


def laplacian(adj: np.ndarray) -> np.ndarray:
    """L = D - A for one [n, n] or a batch [B, n, n] of adjacency matrices."""
    a = np.asarray(adj, dtype=np.float64)
    deg = a.sum(axis=-1)
    return deg[..., :, None] * np.eye(a.shape[-1]) - a


def algebraic_connectivity(adj: np.ndarray) -> np.ndarray:
    """lambda_2 of each graph (float64); 0 for a disconnected graph up to rounding."""
    return np.linalg.eigvalsh(laplacian(adj))[..., 1]


def lambda2(adj: np.ndarray) -> float:
    """lambda_2 of one graph: 0.0 when disconnected or when it has fewer than two robots."""
    a = np.asarray(adj, dtype=np.float64)
    if a.shape[0] < 2:
        return 0.0
    value = float(algebraic_connectivity(a))
    return value if value > CONNECTED_TOL else 0.0


def laplacian_lambda2(ids: Sequence[str], links: Iterable[tuple[str, str]]) -> float:
    """lambda_2 of the graph on ``ids`` (in this order) with these links; 0 for one robot."""
    n = len(ids)
    if n < 2:
        return 0.0
    index = {r: k for k, r in enumerate(ids)}
    lap = np.zeros((n, n))
    for u, v in links:
        i, j = index[u], index[v]
        lap[i, j] = lap[j, i] = -1.0
    lap[np.diag_indices(n)] = -lap.sum(axis=1)
    return float(max(0.0, np.linalg.eigvalsh(lap)[1]))


def fiedler(weights: np.ndarray) -> tuple[float, np.ndarray]:
    """(lambda_2, v) of the weighted graph ``weights`` [n, n]: L = diag(W 1) - W, v a unit
    eigenvector of lambda_2 (summing to 0), its sign such that its largest-magnitude entry
    (the first such, in robot order) is positive. lambda_2 is 0.0 below ``CONNECTED_TOL``
    (disconnected) and for fewer than two robots (v is then zeros)."""
    w = np.asarray(weights, dtype=np.float64)
    n = w.shape[0]
    if n < 2:
        return 0.0, np.zeros(n)
    lap = np.diag(w.sum(axis=1)) - w
    values, vectors = np.linalg.eigh(lap)
    v = vectors[:, 1]
    k = int(np.argmax(np.abs(v)))
    if v[k] < 0:
        v = -v
    value = float(values[1])
    return (value if value > CONNECTED_TOL else 0.0), v
