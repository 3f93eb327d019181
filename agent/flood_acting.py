"""The flood of robots that act, in lockstep: every robot's weighted `LinkState`, round by round.

The batch form of agent/flood.py for robots that move themselves (agent/acting.py), the
reference real robots are checked against and a closed-loop simulator steps: it takes the
team's positions of each round as they come (`ActingFlood.round`), or all at once (`run`).
Robot i of the team is created at the first round with no links, at its first position,
with the team's ids as its team and the range R as its radius (weighted mode). Round t, in
the runtime's order, for every robot still alive (one in ``kills`` dies at the start of
its round: it sends nothing from then on):

1. ``move(p_i(t))``: a new position originates i's record anew;
2. ``message("sim", t)``, with the message-level ``pos`` p_i(t) and ``fiedler`` (i's own
   component after round t - 1) that the runtime adds (``count_bytes``: encoded, counted);
3. the exchange: i receives the message of every live j != i unless ``drop[i, j]``; it
   knows j at q_ij, the position of j's latest message received (this round's, else an
   earlier one; never received: not known); its neighbours are the unit disk
   N_i(t) = {j live, known : |p_i(t) - q_ij| < R} (a dropped sender still counts when in
   range by its last position), ``gone`` = every robot dead by round t (the liveliness
   tokens of the whole team: a robot that acts is a zenoh neighbour of every other);
   ``relink(t, N_i(t), gone)``, then ``step(t, heard, gone)`` with heard the messages of
   N_i(t) received;
4. the outputs (`Round`): each robot's estimate (the weighted lambda_2 of its component, 0
   when the team is split), its own Fiedler component, `others_centroid`. A robot's whole
   Fiedler vector is ``robots[id].fiedler`` (for a controller that reads its neighbours').

``benchmarks/flood_acting.py`` measures it on slowly moving random geometric teams.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace

import numpy as np

from agent.flood import EXPIRE_ROUNDS, LinkState
from agent.wire import Flood, encode


@dataclass(frozen=True)
class Round:
    """Every robot's outputs after round ``t``, in the order of the ids."""

    t: int
    live: np.ndarray  # [n] bool
    estimate: np.ndarray  # [n] float; nan: dead, or no estimate
    fiedler: np.ndarray  # [n] float: its own Fiedler component; nan: dead, or none
    centroid: np.ndarray  # [n, d] float: `others_centroid`; a nan row: dead, or None
    closed: np.ndarray  # [n] bool: its component is closed
    neighbors: tuple[frozenset[str], ...]  # N_i(t) (empty: dead)
    msg_bytes: np.ndarray  # [n] int: its message's encoded size (0: dead, or not counted)


class ActingFlood:
    """The lockstep driver (module docstring): ``round(t, positions, drop)`` per round."""

    def __init__(
        self,
        ids: Sequence[str],
        radius: float,
        kills: Mapping[int, int] | None = None,
        expire_rounds: int = EXPIRE_ROUNDS,
        count_bytes: bool = False,
    ) -> None:
        self.ids = tuple(ids)
        self.index = {r: k for k, r in enumerate(self.ids)}
        self.radius = float(radius)
        self.kills = dict(kills or {})  # robot index -> the round it dies at the start of
        self.expire_rounds = expire_rounds
        self.count_bytes = count_bytes
        self.robots: dict[str, LinkState] = {}
        self.known: np.ndarray | None = None  # [receiver, sender, d]: last position heard

    def alive(self, t: int) -> np.ndarray:
        """[n] bool: the robots not dead by round t."""
        return np.array([self.kills.get(k, t + 1) > t for k in range(len(self.ids))])

    def round(self, t: int, positions: np.ndarray, drop: np.ndarray | None = None) -> Round:
        """Round t on the team's positions [n, d] (a dead robot's row is not read);
        ``drop`` [receiver, sender] bool: messages lost this round."""
        p = np.asarray(positions, dtype=np.float64)
        live = self.alive(t)
        if not self.robots:
            self._start(p)
        assert self.known is not None
        gone = frozenset(r for k, r in enumerate(self.ids) if not live[k])
        msgs, sizes = self._messages(t, p, live)
        heard = live[None, :] & live[:, None] & ~np.eye(len(self.ids), dtype=bool)
        if drop is not None:
            heard &= ~np.asarray(drop, dtype=bool)
        self.known[heard] = np.broadcast_to(p[None, :, :], self.known.shape)[heard]
        around: list[frozenset[str]] = []
        for i, me in enumerate(self.ids):
            if not live[i]:
                around.append(frozenset())
                continue
            near = self._in_range(i, p[i], live)
            got = {r: msgs[r] for r in near if heard[i, self.index[r]]}
            self.robots[me].relink(t, near, gone)
            self.robots[me].step(t, got, gone)
            around.append(near)
        return self._outputs(t, live, tuple(around), sizes, p.shape[1])

    def _start(self, p: np.ndarray) -> None:
        """Every robot at its first position, with no links yet (as the runtime starts)."""
        for k, r in enumerate(self.ids):
            self.robots[r] = LinkState(
                r, (), self.expire_rounds, team=self.ids, radius=self.radius, position=p[k]
            )
        n, d = p.shape
        self.known = np.full((n, n, d), np.nan)

    def _messages(
        self, t: int, p: np.ndarray, live: np.ndarray
    ) -> tuple[dict[str, Flood], np.ndarray]:
        """Steps 1 and 2: every live robot moves and makes its message (sizes counted)."""
        msgs: dict[str, Flood] = {}
        sizes = np.zeros(len(self.ids), dtype=np.int64)
        for k, r in enumerate(self.ids):
            if not live[k]:
                continue
            robot = self.robots[r]
            robot.move(p[k])
            own = robot.fiedler.get(r)
            msgs[r] = replace(robot.message("sim", t), pos=robot.position, fiedler=own)
            if self.count_bytes:
                sizes[k] = len(encode(msgs[r]))
        return msgs, sizes

    def _in_range(self, i: int, here: np.ndarray, live: np.ndarray) -> frozenset[str]:
        """N_i(t): the live robots known within the range of ``here``."""
        assert self.known is not None
        q = self.known[i]
        with np.errstate(invalid="ignore"):
            near = np.linalg.norm(q - here, axis=1) < self.radius  # nan (unknown): False
        near &= live
        near[i] = False
        return frozenset(self.ids[int(j)] for j in np.nonzero(near)[0])

    def _outputs(
        self,
        t: int,
        live: np.ndarray,
        around: tuple[frozenset[str], ...],
        sizes: np.ndarray,
        dim: int,
    ) -> Round:
        n = len(self.ids)
        estimate, own = np.full(n, np.nan), np.full(n, np.nan)
        centroid, closed = np.full((n, dim), np.nan), np.zeros(n, dtype=bool)
        for k, r in enumerate(self.ids):
            if not live[k]:
                continue
            robot = self.robots[r]
            estimate[k] = np.nan if robot.estimate is None else robot.estimate
            own[k] = robot.fiedler.get(r, np.nan)
            c = robot.others_centroid()
            if c is not None and c.shape == (dim,):
                centroid[k] = c
            closed[k] = robot.closed
        return Round(t, live, estimate, own, centroid, closed, around, sizes)


def run(
    ids: Sequence[str],
    radius: float,
    positions: np.ndarray,
    drops: np.ndarray | None = None,
    kills: Mapping[int, int] | None = None,
    count_bytes: bool = False,
) -> list[Round]:
    """`ActingFlood` over rounds 0..T-1 of ``positions`` [T, n, d] (``drops`` [T, n, n]:
    receiver, sender), one `Round` per round."""
    team = ActingFlood(ids, radius, kills, count_bytes=count_bytes)
    pos = np.asarray(positions, dtype=np.float64)
    return [team.round(t, pos[t], None if drops is None else drops[t]) for t in range(pos.shape[0])]
