"""A proven upper bound on lambda_2 from hop levels and degrees, numpy only.

Robot i's *levels* are S_0 = {i}, S_1, ..., S_K: the robots at 0, 1, ..., K hops from it (K its
eccentricity). Every link joins two robots of one level or of two consecutive ones. Let s_k =
|S_k|, M_k the sum of the degrees of S_k and e_k the number of links between S_{k-1} and S_k
(k = 1..K). Every robot of S_k has at least one link back into S_{k-1}, so

    e_k <= E_k = min(M_k - s_{k+1}, M_{k-1} - s_{k-1})        (s_{K+1} = 0; for k = 1 the
                                                              second term is M_0: robot i
                                                              has no back-link)

(level k's degrees less at least one back-link of each robot of level k + 1; level k - 1's
degrees less at least one back-link of each of its own robots). For any f_0..f_K with sum over
k of s_k f_k = 0, the vector x (x_v = f_k for v in S_k) is orthogonal to the all-ones vector and

    lambda_2 <= x'Lx / x'x = sum_k e_k (f_k - f_{k-1})^2 / sum_k s_k f_k^2
                          <= sum_k E_k (f_k - f_{k-1})^2 / sum_k s_k f_k^2

(Courant-Fischer; links inside a level add nothing to x'Lx). The least right-hand side is the
second-smallest eigenvalue of the weighted path with vertex weights s_k and link weights E_k:
`level_bound`. It is a bound, not an estimate: exact on paths, within a few per cent on rings
and on stars of up to 50 robots, 1.2-2.9 times lambda_2 (median over graphs) on lattices,
platoons, trees and unit-square teams, up to 4 on clusters joined by a link or two, where the
bottleneck hides inside wide levels (docs/trust.md). `team_bound` is the least over every
robot's levels.

What a robot needs for its own: its levels and the team's degrees. The agreement gives it
both (agent/rounds.py `Agreement`: a pair first learnt in agreement round k is of a robot k
hops away; every robot's degree comes with its pair), and every robot logs its bound in its
final record (`upper_bound`, docs/protocol.md). The orchestrator computes `team_bound` from
the topology for the summary and the `bound` warning (orchestrator/results/trust.py): the
least of the robots' own bounds, in a fault-free run (tests/orchestrator/test_orch_trust.py).
"""

from __future__ import annotations

import numpy as np


def cut(interval: tuple[float, float], bound: float) -> tuple[float, float]:
    """An interval for lambda_2 with its upper end cut at a proven ``bound`` (it loses no
    coverage: lambda_2 is never above the bound); unchanged when it lies wholly above it
    (then it cannot hold lambda_2, and cutting would leave nothing) or below it."""
    lo, hi = interval
    return (lo, min(hi, bound)) if lo < bound else (lo, hi)


def hop_distances(adjacency: np.ndarray) -> np.ndarray:
    """[n, n] hop distance between every two robots (-1: not connected), breadth first."""
    a = np.asarray(adjacency) > 0
    n = len(a)
    dist = np.full((n, n), -1, dtype=np.int64)
    np.fill_diagonal(dist, 0)
    reach = np.eye(n, dtype=bool)
    frontier = reach.copy()
    af = a.astype(np.float32)
    k = 0
    while frontier.any():
        k += 1
        nxt = ((frontier.astype(np.float32) @ af) > 0) & ~reach
        dist[nxt] = k
        reach |= nxt
        frontier = nxt
    return dist


def level_bound(dist: np.ndarray, degrees: np.ndarray) -> float:
    """The bound of the module docstring from one robot's hop distances ``dist`` [n] (to every
    robot of its connected team) and the team's ``degrees`` [n]; inf for a team of one or
    distances that are no breadth-first levels (an empty level, not one robot at 0)."""
    d = np.asarray(dist, dtype=np.int64)
    if len(d) < 2 or (d < 0).any():
        return float("inf")
    levels = int(d.max()) + 1
    s = np.bincount(d, minlength=levels).astype(np.float64)
    if not s.all() or s[0] != 1:
        return float("inf")  # not the levels of a breadth-first search from one robot
    mass = np.bincount(d, weights=np.asarray(degrees, dtype=np.float64), minlength=levels)
    up = mass - np.append(s[1:], 0.0)  # level k's degrees less level k + 1's back-links
    down = mass - s  # level k's degrees less its own back-links (level 0 has none)
    down[0] = mass[0]
    weight = np.minimum(up[1:], down[:-1])  # E_k, k = 1..K
    lap = np.zeros((levels, levels))
    k = np.arange(1, levels)
    lap[k, k - 1] = lap[k - 1, k] = -weight
    lap[np.diag_indices(levels)] = -lap.sum(axis=1)
    r = 1.0 / np.sqrt(s)
    return float(np.linalg.eigvalsh(r[:, None] * lap * r[None, :])[1])


def team_bound(adjacency: np.ndarray) -> float:
    """The least `level_bound` over every robot of a connected team (inf for fewer than two
    robots or a disconnected team)."""
    a = np.asarray(adjacency) > 0
    if len(a) < 2:
        return float("inf")
    dist = hop_distances(a)
    if (dist < 0).any():
        return float("inf")
    degrees = a.sum(axis=1)
    return min(level_bound(dist[i], degrees) for i in range(len(a)))
