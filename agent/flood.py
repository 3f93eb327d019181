"""The exact estimator: flood link-state records, then solve the team's Laplacian locally.

As a link-state routing protocol (OSPF, IS-IS) does, every robot originates one record,
(robot, sequence number, its up links), and forwards each record that is new to it, once.
After ecc(i) rounds robot i holds every record of its connected team and computes lambda_2 of
that topology exactly (numpy ``eigvalsh``), with no weights and no training. A message holds
only what its sender learnt since its last one (the whole database never travels at once), so
it stays small at 1,000 robots (docs/protocol.md "flood" measures it).

**What a robot holds.** ``db``: the newest record of every robot it has heard of. A link u-v
is *confirmed* when u's record lists v and v's record lists u. Its *component* is the robots
it reaches over confirmed links; the component is *closed* when every link that a member's
record lists is confirmed (every robot it names has reported, and agrees). In a fault-free
run the component is then the whole team and the estimate exact; the log's ``exact_round``
is the round after which it was last closed. Before that the estimate is lambda_2 of the
component held so far: the value of a sub-team, **not a bound** (a sub-team's lambda_2 may lie
above or below the team's: adding robots can lower it, adding links raises it).

**Forwarding, reliably.** Robot j keeps a log of the records it forwards (its own versions
included), in the order it learnt them, and sends log[start:end] (the records of it still
current, at most ``BUDGET_BYTES`` of them; the rest goes next round). Each message also acks,
per neighbour, how much of that neighbour's log the sender holds without a gap. A robot whose
neighbour's ack is short of what it had sent (a message lost: dropped, late, a stall) goes
back to that point (go-back-N): a lost message costs rounds, never a record.

**Links that go.** A neighbour whose liveliness token vanishes (a kill: zenoh sees the TCP link
close) is cut at once; one not heard for ``EXPIRE_ROUNDS`` rounds in a row (a partition, a
stall) is cut then; either way the robot originates a new record (sequence + 1) without it.
A dead robot's own last record still lists its neighbours, but no survivor lists it back, so
none of its links is confirmed: the survivors' component, closed, is the surviving team, or
after a partition each robot's own group. A cut neighbour heard again is linked again (a new
record). A neighbour that sent its final message is finished, not cut. On a moving team the
world says which neighbours a round links (agent/moving.py): `LinkState.relink` takes the new
set before the round's message, links and cuts at once, and originates a new record. A
moving robot knows its team (the links file's robots): once its component is closed and is
not the whole live team, the team is disconnected and it estimates 0. A robot whose token
vanished is buried: a neighbour originates a tombstone for it (no links, its sequence + 1),
which floods like any record, so the survivors of a kill do not count it (`_bury`).

**When a robot stops.** After a round in which its component was closed, it learnt nothing,
sent nothing, and every linked, unfinished neighbour was heard and acked its whole log, it
sends one last message marked final and stops, and declares its ``done`` token (its
neighbours then wait for it no more, and never cut it: the token tells them even when the
final message is lost): in a fault-free run after its eccentricity + 2 rounds. It stops at
``--rounds`` in any case. A robot that stopped hears no more news: a link that goes while the
team is stopping (its ends take ``EXPIRE_ROUNDS`` to cut it) may reach only part of the team,
which then ends with other links than the rest (the report's ``split`` warning compares the
robots' components and links). A variant that held every robot back while any link had been
silent for 2 rounds in a row (a "settled" flag spread a hop a round) was tried on
2026-12-17 and not kept: with 5 % of the states dropped, all 10 rgg-square teams of 25 and
50 robots ran to the 128-round cap; as it is, the same teams stop after 9-27 rounds, exact
(benchmarks/flood_drops.py).

**The solve.** The Laplacian of the component in robot-id order, dense ``numpy.linalg
.eigvalsh`` (benchmarks/flood_solve.py measures it against a numpy Lanczos: dense wins up
to 1,000 robots and is exact), redone only when the component's links change; before
closure only for components of at most ``PARTIAL_SOLVE_MAX`` robots (the estimate is then
None), so a 1,000-robot team does not solve a growing graph every round.

**Robots that act** (weighted mode: ``radius`` R given, agent/acting.py). Such a robot's
records carry its position as it was when it made the record (`Record.pos`); `move` takes
its position of the round, before the round's message, and, when it changed, originates its
record anew (sequence + 1, the same links, the new position): on a moving team every robot
re-originates every round. The solve is then weighted: the component's Laplacian
L = diag(W 1) - W in robot-id order, W_uv = w(|p_u - p_v|) (agent/radio.py `link_weight`,
range R) for every confirmed link u-v, p_u and p_v the positions of u's and v's records
held, and 0 between robots not linked; `graphs.fiedler` gives lambda_2 and the unit Fiedler
vector with its sign fixed, so every robot holding the same records holds the same vector
(`fiedler`: member -> its entry). A link where either record lacks a position weighs 1. A
confirmed link whose records' positions are R or more apart weighs 0 (records of different
rounds, or an end that counted the other by a stale position): it still joins the
component (it is confirmed), but adds nothing to L, so a component held together only by
such links has weighted lambda_2 0. The weighted solve is redone when the component, its
links or a member's record position change. The moving team's 0 when split stays
(`_team_estimate`; `fiedler` is then still the component's vector), and `others_centroid`
is where the rest of the team was last known to be (the controller goes there to
reconnect). Without a radius nothing of this happens: the solve is unweighted and records
carry no position (unless one is given).

`simulate` is the batch form: every robot's `LinkState` in lockstep, fed by the same masks
as agent/simulate.py (drops, kills, late robots), the reference real runs are checked against;
agent/flood_acting.py is the batch form for robots that act (positions round by round).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from agent.graphs import fiedler, laplacian_lambda2
from agent.radio import link_weight
from agent.wire import Flood, Record, encode

Point = tuple[float, ...]

#: a linked neighbour not heard for this many rounds in a row is cut (a partition, a stall):
#: at 20 % drops a link flaps once in 1 / 0.2^4 = 625 link-rounds
EXPIRE_ROUNDS = 4
#: at most about this many bytes of records and acks in one message (the wire's limit is
#: 64 KiB); one record is always sent, so a record bigger than this goes alone
BUDGET_BYTES = 32 << 10
#: a component that is not closed yet is solved only up to this many robots
PARTIAL_SOLVE_MAX = 300
#: the state vector a flood robot reports (``h`` of its result): these, in this order
STATE_FIELDS = ("estimate", "component", "closed", "records")
DIM = len(STATE_FIELDS)


class LinkState:
    """One robot's link-state database, its forwarding log and its estimate; with a
    ``radius``, a robot that acts (weighted mode, module docstring), at ``position``."""

    def __init__(
        self,
        me: str,
        neighbors: Iterable[str],
        expire_rounds: int = EXPIRE_ROUNDS,
        team: Iterable[str] | None = None,
        radius: float | None = None,
        position: Sequence[float] | np.ndarray | None = None,
    ) -> None:
        self.me = me
        #: weighted mode: the range R of the link weights (agent/radio.py), else None
        self.radius = None if radius is None else float(radius)
        #: my position, carried by my records (`move`); None: records without one
        self.position = None if position is None else _point(position)
        self._moved = False  # `move` made my record anew since the last step
        #: a moving team's robots (agent/moving.py), else None: see `_team_estimate`
        self.team = None if team is None else frozenset(team)
        self.neighbors = frozenset(neighbors)
        self.expire_rounds = expire_rounds
        self.linked: set[str] = set(self.neighbors)
        self.silent = dict.fromkeys(self.neighbors, 0)  # rounds in a row not heard
        self.finished: set[str] = set()
        self.got = dict.fromkeys(self.neighbors, 0)  # their logs, held without a gap
        self.acked = dict.fromkeys(self.neighbors, 0)  # my log, as they last acked it
        self.db: dict[str, Record] = {}
        self.log: list[Record] = []
        self.cursor = 0  # the next log entry to send
        self.sent_end = 0  # my log's length after my last message
        self.sent_any = False  # my last message carried records
        self._before = 0  # my log's length before my last message (what acks should reach)
        self.learnt = False  # the last step accepted a record (or made mine anew)
        self.seq = -1
        self.estimate: float | None = None
        #: weighted mode: my component's unit Fiedler vector, by member ({}: no estimate;
        #: always {} when not weighted)
        self.fiedler: dict[str, float] = {}
        self.component: tuple[str, ...] = ()
        self.closed = False
        self.exact_round: int | None = None
        self.links_held = 0  # confirmed links in my component
        self.rewinds = 0
        self._rewound: dict[str, tuple[int, int]] = {}  # neighbour -> (ack, round) gone back to
        self._solved: tuple[object, ...] | None = None  # what the estimate was solved for
        self._lambda2 = 0.0  # weighted mode: lambda_2 of what was solved
        self._originate()
        self._update(-1)

    # -- records --------------------------------------------------------------------------

    def _originate(self) -> None:
        self.seq += 1
        rec = Record(self.me, self.seq, frozenset(self.linked), self.position)
        self.db[self.me] = rec
        self.log.append(rec)

    def _accept(self, rec: Record) -> bool:
        if rec.origin == self.me:  # I am the authority on my own links
            mine = self.db[self.me]
            if rec.seq > mine.seq or (rec.seq == mine.seq and rec.neighbors != mine.neighbors):
                # a tombstone of me (a moving team thought me dead): outnumber it
                self.seq = rec.seq
                self._originate()
                return True
            return False
        old = self.db.get(rec.origin)
        if old is not None and old.seq >= rec.seq:
            return False
        self.db[rec.origin] = rec
        self.log.append(rec)
        return True

    # -- a round --------------------------------------------------------------------------

    def message(self, run: str, t: int, final: bool = False) -> Flood:
        """My message of round t: log[cursor:...] up to BUDGET_BYTES, and my acks."""
        start = end = self.cursor
        out: list[Record] = []
        used = sum(len(n) + 8 for n in self.neighbors)  # the acks come first
        while end < len(self.log):
            rec = self.log[end]
            if self.db.get(rec.origin) is rec:  # superseded entries are skipped
                if out and used + rec.size() > BUDGET_BYTES:
                    break
                out.append(rec)
                used += rec.size()
            end += 1
        self.cursor = self.sent_end = end
        self.sent_any = end > start
        acks = {n: self.got[n] for n in sorted(self.neighbors)}
        return Flood(run, self.me, t, tuple(out), start, end, acks, final)

    def step(
        self,
        t: int,
        heard: Mapping[str, Flood],
        gone: Iterable[str] = (),
        finished: Iterable[str] = (),
    ) -> None:
        """Take round t's messages (by sender); ``gone``: neighbours whose liveliness token
        vanished; ``finished``: those whose ``done`` token is up (their final message may
        have been lost: a token is not). A finished neighbour is never cut."""
        self.finished.update(finished)
        learnt, self._moved = self._moved, False
        for sender in sorted(heard):
            msg = heard[sender]
            if msg.start <= self.got[sender]:
                self.got[sender] = max(self.got[sender], msg.end)
            for rec in msg.records:
                learnt |= self._accept(rec)
            self.acked[sender] = int(msg.acks.get(self.me, 0))
            if msg.final:
                self.finished.add(sender)
        links = set(self.linked)
        gone = set(gone) - self.finished
        for n in sorted(self.neighbors):
            if n in heard:
                self.silent[n] = 0
                links.add(n)
            elif n not in self.finished:
                self.silent[n] += 1
                if self.silent[n] >= self.expire_rounds:
                    links.discard(n)
            if n in gone:
                links.discard(n)
        if self.team is not None:
            learnt |= self._bury(gone)
        if links != self.linked:
            self.linked = links
            self._originate()
            learnt = True
        # go back to what a neighbour acked, if it holds less than I had sent before this
        # round (its ack in this round's message covers my messages up to the last round)
        # (the ack of the round after a rewind predates the resend: not a second loss)
        for n in sorted(heard):
            ack = self.acked[n]
            if n in self.linked and ack < self._before and self._rewound.get(n) != (ack, t - 1):
                self.cursor = min(self.cursor, ack)
                self._rewound[n] = (ack, t)
                self.rewinds += 1
        self._before = self.sent_end
        self.learnt = learnt
        if learnt:
            self._update(t)

    def _update(self, t: int) -> None:
        """Component, closure and (when its links changed; weighted: or a position) the
        estimate."""
        db = self.db

        def confirmed(u: str, v: str) -> bool:
            rec = db.get(v)
            return rec is not None and u in rec.neighbors

        seen, todo = {self.me}, [self.me]
        while todo:
            u = todo.pop()
            for v in db[u].neighbors:
                if v not in seen and confirmed(u, v):
                    seen.add(v)
                    todo.append(v)
        comp = tuple(sorted(seen))
        closed = all(confirmed(u, v) for u in comp for v in db[u].neighbors)
        links = tuple(
            sorted((u, v) for u in comp for v in db[u].neighbors if u < v and confirmed(u, v))
        )
        cut_off = self._team_estimate(comp, closed)
        if self.radius is not None:
            self._solve_weighted(comp, links, closed, cut_off)
        elif cut_off is not None:
            self.estimate, self._solved = cut_off, None
        elif closed or len(comp) <= PARTIAL_SOLVE_MAX:
            if self._solved != (comp, links):
                self.estimate = laplacian_lambda2(comp, links)
                self._solved = (comp, links)
        elif self._solved is None or self._solved[0] != comp:
            self.estimate = None
        if closed and not (self.closed and self.component == comp):
            self.exact_round = t
        if not closed:
            self.exact_round = None
        self.component, self.closed = comp, closed
        self.links_held = len(links)

    def _solve_weighted(
        self,
        comp: tuple[str, ...],
        links: tuple[tuple[str, str], ...],
        closed: bool,
        cut_off: float | None,
    ) -> None:
        """Weighted mode: lambda_2 and the Fiedler vector of my component's weighted
        Laplacian (module docstring), solved again when the component, its links or a
        member's position changed; the estimate is ``cut_off`` when there is one (split)."""
        if closed or len(comp) <= PARTIAL_SOLVE_MAX:
            where = tuple(self.db[u].pos for u in comp)
            if self._solved != (comp, links, where):
                assert self.radius is not None
                w = link_weights(comp, links, where, self.radius)
                self._lambda2, vector = fiedler(w)
                self.fiedler = {u: float(x) for u, x in zip(comp, vector, strict=True)}
                self._solved = (comp, links, where)
            self.estimate = self._lambda2 if cut_off is None else cut_off
        elif self._solved is None or self._solved[0] != comp:
            self.estimate, self.fiedler = None, {}

    def move(self, position: Sequence[float] | np.ndarray) -> bool:
        """My position in this round (before its message): when it differs from my
        record's, my record is made anew (sequence + 1, the same links, this position).
        True when it did."""
        p = _point(position)
        if p == self.position:
            return False
        self.position = p
        self._originate()
        self.learnt = self._moved = True
        return True

    def others_centroid(self) -> np.ndarray | None:
        """The mean of the positions in the records of the robots I hold a record of (of
        the team, when I know it) that are not in my component and not buried (an empty
        record: `_bury`); None when there is none (or none has a position)."""
        mine = set(self.component)
        far = [
            rec.pos
            for r, rec in self.db.items()
            if r not in mine
            and rec.neighbors
            and rec.pos is not None
            and (self.team is None or r in self.team)
        ]
        return np.mean(np.array(far, dtype=np.float64), axis=0) if far else None

    def _bury(self, gone: Iterable[str]) -> bool:
        """A moving team: originate a tombstone (no links, the dead robot's sequence + 1) for
        each robot whose liveliness token vanished, so the whole team learns it is gone and
        does not count it (`_team_estimate`). A robot out of reach keeps its last record
        (a lone robot's own empty record can reach no one: an empty record is a tombstone);
        one thought dead that is heard again outnumbers its tombstone (`_accept`)."""
        buried = False
        for n in sorted(gone):
            rec = self.db.get(n)
            if n != self.me and rec is not None and rec.neighbors:
                tomb = Record(n, rec.seq + 1, frozenset())
                self.db[n] = tomb
                self.log.append(tomb)
                buried = True
        return buried

    def _team_estimate(self, comp: tuple[str, ...], closed: bool) -> float | None:
        """A moving team's estimate once my component is closed: 0 when it is not the whole
        live team (some robot of the team is out of my reach: the team is disconnected and
        its lambda_2 is 0), else the component's. None: no override (not closed, static)."""
        if self.team is None or not closed:
            return None
        dead = {r for r, rec in self.db.items() if r != self.me and not rec.neighbors}
        return None if set(comp) == self.team - dead else 0.0

    def relink(self, t: int, neighbors: Iterable[str], gone: Iterable[str] = ()) -> bool:
        """A moving team's neighbours from round ``t`` on (agent/moving.py): a gained one
        starts afresh (nothing held of its log, nothing of mine acked: go-back-N sends it my
        whole log), a lost one is cut, and one in ``gone`` (its liveliness token vanished:
        killed) is not linked; a change originates my record anew (sequence + 1). True when
        the set changed."""
        new = frozenset(neighbors)
        if new == self.neighbors:
            return False
        for n in new - self.neighbors:
            self.silent[n] = self.got[n] = self.acked[n] = 0
            self._rewound.pop(n, None)
            self.finished.discard(n)
        self.neighbors = new
        self.linked = set(new) - set(gone)  # the world links them: cut by silence or a kill
        self._originate()
        self.learnt = True
        self._update(t - 1)
        return True

    def quiet(self) -> bool:
        """Whether I may stop: closed, nothing learnt or sent last round, nothing left to
        send, and every linked, unfinished neighbour heard and holding my whole log."""
        if not self.closed or self.learnt or self.sent_any or self.cursor < len(self.log):
            return False
        waiting = self.linked - self.finished
        return all(self.silent[n] == 0 and self.acked[n] >= len(self.log) for n in waiting)

    def state(self) -> np.ndarray:
        """The state vector of STATE_FIELDS (estimate -1 when there is none)."""
        est = -1.0 if self.estimate is None else self.estimate
        return np.array([est, len(self.component), float(self.closed), len(self.db)])


def _point(position: Sequence[float] | np.ndarray) -> Point:
    """A position as a tuple of floats."""
    return tuple(float(x) for x in np.asarray(position, dtype=np.float64).ravel())


def link_weights(
    comp: Sequence[str],
    links: Iterable[tuple[str, str]],
    where: Sequence[Point | None],
    radius: float,
) -> np.ndarray:
    """W [n, n] of the robots ``comp`` (in this order) at ``where`` (their records'
    positions): W_uv = w(|p_u - p_v|, radius) (agent/radio.py `link_weight`, the distance
    as agent/radio.py `link_lengths` computes it) for each link u-v, 1 when either position
    is missing (or has fewer coordinates than the others), else 0."""
    index = {r: k for k, r in enumerate(comp)}
    pairs = np.array([(index[u], index[v]) for u, v in links], dtype=np.int64).reshape(-1, 2)
    i, j = pairs[:, 0], pairs[:, 1]
    dims = {len(x) for x in where if x is not None}
    dim = max(dims, default=0)
    pos = np.array([x if x is not None and len(x) == dim else (np.nan,) * dim for x in where])
    pos = pos.reshape(len(comp), dim)
    d = np.sqrt(((pos[i] - pos[j]) ** 2).sum(-1))
    weight = np.where(np.isnan(d), 1.0, link_weight(np.nan_to_num(d, nan=0.0), radius))
    w = np.zeros((len(comp), len(comp)))
    w[i, j] = w[j, i] = weight
    return w


@dataclass
class Outcome:
    """The batch form's result for one robot."""

    estimate: float | None
    closed: bool
    exact_round: int | None
    rounds: int
    component: tuple[str, ...]
    estimates: list[float | None]  # after each round
    sent_bytes: int = 0  # the encoded size of every message it sent (agent/wire.py)
    msg_bytes_max: int = 0


def simulate(
    ids: Sequence[str],
    adjacency: np.ndarray,
    rounds: int,
    heard: object | None = None,
    killed: Mapping[str, int] | None = None,
    expire_rounds: int = EXPIRE_ROUNDS,
    count_bytes: bool = False,
) -> dict[str, Outcome]:
    """Every robot's flood in lockstep, as the runtime runs it: round t, each robot still
    going sends its message; robot i takes those of its neighbours that ``heard.mask(t)``
    (agent/simulate.Heard; default: every link) lets through; a robot in ``killed`` dies at
    the start of that round (its neighbours see its token go in that round); a robot stops
    after its final message, as in agent/runtime.py, and its neighbours see its ``done``
    token from the next round on. ``count_bytes``: encode every message to count its bytes."""
    a = np.asarray(adjacency) > 0
    index = {r: k for k, r in enumerate(ids)}
    nbrs = {r: [ids[int(j)] for j in np.nonzero(a[index[r]])[0]] for r in ids}
    robots = {r: LinkState(r, nbrs[r], expire_rounds) for r in ids}
    killed = dict(killed or {})
    stopped: dict[str, int] = {}  # robot -> the round of its final message
    history: dict[str, list[float | None]] = {r: [] for r in ids}
    done_rounds = dict.fromkeys(ids, 0)
    sizes: dict[str, list[int]] = {r: [] for r in ids}
    for t in range(rounds):
        live = [r for r in ids if killed.get(r, rounds + 1) > t and r not in stopped]
        if not live:
            break
        msgs = {r: robots[r].message("sim", t, final=robots[r].quiet()) for r in live}
        if count_bytes:
            for r, m in msgs.items():
                sizes[r].append(len(encode(m)))
        mask = None if heard is None else heard.mask(t)  # type: ignore[attr-defined]
        finals = [r for r in live if msgs[r].final]
        for r in live:
            if msgs[r].final:
                continue
            got = {
                s: msgs[s]
                for s in nbrs[r]
                if s in msgs and (mask is None or mask[index[r], index[s]] > 0)
            }
            gone = [s for s in nbrs[r] if killed.get(s, rounds + 1) <= t]
            done = [s for s in nbrs[r] if stopped.get(s, t) < t]  # done token seen by now
            robots[r].step(t, got, gone, done)
            history[r].append(robots[r].estimate)
            done_rounds[r] = t + 1
        for r in finals:
            stopped[r] = t
    return {
        r: _outcome(s, done_rounds[r], history[r], sizes[r])
        for r, s in robots.items()
        if r not in killed
    }


def _outcome(
    robot: LinkState, rounds: int, estimates: list[float | None], sizes: list[int]
) -> Outcome:
    """`simulate`'s result for one robot that ran ``rounds`` rounds and sent messages of
    ``sizes`` bytes (none counted: empty)."""
    return Outcome(
        robot.estimate,
        robot.closed,
        robot.exact_round,
        rounds,
        robot.component,
        estimates,
        sum(sizes),
        max(sizes, default=0),
    )
