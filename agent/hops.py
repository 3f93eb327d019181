"""The hop profile: how much of its team a robot reaches within t hops, t = 1..T.

A model whose config lists ``readout_inputs: ["hops"]`` (weights format, agent/weights.py)
reads out from its final state h(T) *and* this profile (docs/general-model.md: the readout
cannot see a team's shape from h alone; the profile is where a robot sits in it). The robots
learn it during the T model rounds at no extra message: every ``state`` message of such a run
also carries ``ids``, the sender's ball (the robot ids it knows within ``round`` hops, its own
included; docs/protocol.md). Robot i's ball after round t is

    B(i, 0) = {i},    B(i, t + 1) = B(i, t)  U  the union over neighbours j of L(i, j, t)

where L(i, j, t) is the ball j sent in round t, or, when i did not hear j that round (late,
dropped, dead), the last ball i heard from j ({j} if none: a robot knows its neighbours). In
a fault-free connected team B(i, t) is exactly the set of robots within t hops of i.

The readout's extra inputs are, with n the team size (``--team-size``) and s_t = |B(i, t)|
for t = 1..T (s_0 = 1)::

    f_t        = min(s_t, n) / n             t = 1..T   the fraction of the team within t hops
    ln n
    ln max(d_i, 1)                                      d_i: the robot's degree
    ln ecc     ecc = 1 + #{t : f_t < 1}                 its eccentricity, T + 1 if not reached
    ln dist    dist = sum over t = 0..T of (1 - f_t)    mean over the team of min(hops, T + 1)

(``dist`` is at least (n - 1) / n; f_0 = 1 / n.) T + 4 values in this order, float64.
A read-out before round T (the learned model's partial round estimates: agent/algorithms.py
`Learned.hops`, docs/protocol.md) has s_1..s_{t+1} only; s_{t+2}..s_T are padded with s_{t+1}.
`hop_features` computes them from ball sizes; `ball_sizes` is the batch form of the rounds
(fault-free, all robots of one or many graphs at once); `Ball` is one robot's side.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping

import numpy as np

#: the names a weights file may list in ``readout_inputs``
READOUT_INPUTS = ("hops",)
EXTRA = 4  # values after the T fractions: ln n, ln degree, ln ecc, ln dist


def width(steps: int) -> int:
    """How many values the hop profile adds to the readout's input."""
    return steps + EXTRA


def hop_features(sizes: np.ndarray, n: int, degree: np.ndarray | float) -> np.ndarray:
    """The readout's extra inputs [..., T + 4] from ball sizes ``sizes`` [..., T] (s_1..s_T)
    of a team of ``n`` robots, and the robots' degrees [...]."""
    s = np.asarray(sizes, dtype=np.float64)
    if n < 1:
        raise ValueError(f"team size must be >= 1, not {n}")
    frac = np.minimum(s, n) / n
    ecc = 1.0 + (frac < 1.0).sum(axis=-1)
    dist = np.maximum((1.0 - 1.0 / n) + (1.0 - frac).sum(axis=-1), 1.0 / n)
    deg = np.broadcast_to(np.asarray(degree, dtype=np.float64), ecc.shape)
    extra = np.stack(
        [np.full(ecc.shape, np.log(n)), np.log(np.maximum(deg, 1.0)), np.log(ecc), np.log(dist)],
        axis=-1,
    )
    return np.concatenate([frac, extra], axis=-1)


def ball_sizes(adjacency: np.ndarray, steps: int) -> np.ndarray:
    """s_1..s_T [..., n, T] of every robot of a fault-free team (adjacency [..., n, n])."""
    a = np.asarray(adjacency) > 0
    n = a.shape[-1]
    reach = a | np.eye(n, dtype=bool)
    step = reach.astype(np.float32)
    out = [reach.sum(axis=-1)]
    for _ in range(1, steps):
        reach = (reach.astype(np.float32) @ step) > 0
        out.append(reach.sum(axis=-1))
    return np.stack(out, axis=-1)


def graph_features(adjacency: np.ndarray, steps: int) -> np.ndarray:
    """`hop_features` of every robot of fault-free teams (adjacency [..., n, n])."""
    a = np.asarray(adjacency) > 0
    return hop_features(ball_sizes(a, steps), a.shape[-1], a.sum(axis=-1))


class Ball:
    """One robot's ball over the model rounds (module docstring)."""

    def __init__(self, me: str, neighbors: Iterable[str]) -> None:
        self.members: set[str] = {me}
        self.last: dict[str, frozenset[str]] = {j: frozenset((j,)) for j in neighbors}
        self.sizes: list[int] = []  # s_1, s_2, ... after each round

    def ids(self) -> list[str]:
        """What I send in this round's state: my ball, sorted."""
        return sorted(self.members)

    def hear(self, balls: Mapping[str, Iterable[str]]) -> None:
        """End of a round: the balls my neighbours sent in it (those heard), by sender."""
        for j, ids in balls.items():
            if j in self.last:
                self.last[j] = frozenset(ids)
        for ball in self.last.values():
            self.members |= ball
        self.sizes.append(len(self.members))

    def features(self, n: int) -> np.ndarray:
        """My readout's extra inputs after the rounds heard so far."""
        return hop_features(np.asarray(self.sizes), n, float(len(self.last)))
