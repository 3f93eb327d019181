"""The batch form of a run, faults included: every robot's rounds at once, in numpy.

A real run (agent/runtime.py) and this simulation see the same rounds: in round t robot i
combines the states of the neighbours it *heard*; `Heard` says who that is. The faults it
models are the reproducible ones:

* ``drop p`` (``--drop SENDER:P`` on every robot for every neighbour, or on the receiving ends
  ``drop_pairs`` names; rounds 0..T-1): robot i does not hear j in round t when
  ``uniform("l2gnn-drop", seed, i, j, t) < p``, the very coin the agent flips
  (agent/faults.py drop_predicate);
* ``kill`` (a robot SIGKILLs itself at the start of round r, ``--exit-at-round r``): from
  round r on nobody hears it and it has no estimate;
* ``late`` (robot k not heard in rounds FROM..UNTIL-1: what a stall of that many rounds does to
  its neighbours, while the stalled robot, once resumed, still gets their buffered states).
  A real stall is timed in ms, so how many rounds it costs depends on the machine: only drops
  and kills are bit-reproducible, and only they are checked against real runs
  (tests/agent/test_classical.py, `benchmarks/sweep_real.py`).

A model whose readout reads hop profiles (agent/hops.py) gets them from the same masks: a robot
keeps the last ball it heard from each neighbour (`ball_sizes`), as agent/hops.py `Ball` does.

The agreement (flooding the readouts after the model rounds) is exact within each connected
group of the surviving robots, so the agreed estimate of a robot is ``to_estimate`` of the mean
readout over its group.

**A moving team** (agent/moving.py): `Heard.moving` takes the graph of every round; its
``adjacency`` is their union (every robot ever linked: a robot's ``--neighbors``, the
classical estimator's degree bound) and round t's mask starts from round t's links only (the
gate: a state from a robot not linked in that round is dropped). `gnn_moving` runs a model in
windows of its T rounds as `Windowed` does: h restarts at every window's first round from that
round's degree (a hop model's ball too, from that round's neighbours: agent/hops.py `Ball`
hears only them for the rest of the window) and every round gives a readout, the window's
last one the answer. `flood_moving` is every robot's `LinkState` in lockstep, relinked to
round t's neighbours before its message of round t, never stopping early, knowing its team;
`classical_run` of a moving `Heard` counts a neighbour not heard only while it is linked.
tests/orchestrator/test_orch_moving_batch.py checks all three against real processes.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from agent.inputs import uniform


@dataclass(frozen=True)
class Heard:
    """Who hears whom in each round of a team of ``ids`` (rows: receivers)."""

    ids: tuple[str, ...]
    adjacency: np.ndarray
    seed: int = 0
    drop_p: float = 0.0
    drop_until: int | None = None  # drops in rounds 0..until-1 (None: every model round)
    #: (receiver, sender) -> p: drops on these receiving ends only (a link: both pairs)
    drop_pairs: Mapping[tuple[str, str], float] = field(default_factory=dict)
    killed: Mapping[str, int] = field(default_factory=dict)  # robot -> round it dies at
    late: Mapping[str, tuple[int, int]] = field(default_factory=dict)  # robot -> rounds
    #: a moving team: the adjacency [n, n] of every round (``adjacency``: their union); a
    #: round past the last has the last one's links
    rounds: tuple[np.ndarray, ...] | None = None

    @classmethod
    def moving(cls, ids: Sequence[str], rounds: Sequence[np.ndarray], **faults: object) -> Heard:
        """A moving team of ``ids`` whose round t has the links of ``rounds[t]`` (module
        docstring); ``faults``: the other fields."""
        per = tuple((np.asarray(a) > 0).astype(np.float64) for a in rounds)
        union = np.maximum.reduce(per) if per else np.zeros((len(ids), len(ids)))
        return cls(tuple(ids), union, rounds=per, **faults)  # type: ignore[arg-type]

    def links(self, t: int) -> np.ndarray:
        """[n, n] float: the links of round t (every round the same for a static team)."""
        if self.rounds is None:
            return (np.asarray(self.adjacency) > 0).astype(np.float64)
        return self.rounds[min(max(t, 0), len(self.rounds) - 1)].copy()

    def mask(self, t: int) -> np.ndarray:
        """[n, n] float: 1 where receiver i hears sender j in round t."""
        a = self.links(t)
        ids = self.ids
        index = {r: k for k, r in enumerate(ids)}
        for robot, r in self.killed.items():
            if t >= r:
                a[:, index[robot]] = 0.0
                a[index[robot], :] = 0.0  # it runs no more rounds
        for robot, (lo, hi) in self.late.items():
            if lo <= t < hi:
                a[:, index[robot]] = 0.0
        if self.drop_until is None or t < self.drop_until:
            for i, j in zip(*np.nonzero(a), strict=True):
                p = max(self.drop_p, self.drop_pairs.get((ids[i], ids[j]), 0.0))
                if p > 0 and uniform("l2gnn-drop", self.seed, ids[i], ids[j], t) < p:
                    a[i, j] = 0.0
        return a

    def alive(self) -> np.ndarray:
        """[n] bool: the robots that finish (not killed)."""
        return np.array([r not in self.killed for r in self.ids])

    def groups(self) -> list[list[int]]:
        """Connected groups of the surviving robots (over the topology's links)."""
        alive = self.alive()
        a = np.asarray(self.adjacency) > 0
        seen: set[int] = set()
        out = []
        for s in range(len(self.ids)):
            if not alive[s] or s in seen:
                continue
            stack, group = [s], []
            seen.add(s)
            while stack:
                v = stack.pop()
                group.append(v)
                for w in np.nonzero(a[v])[0]:
                    if alive[w] and w not in seen:
                        seen.add(int(w))
                        stack.append(int(w))
            out.append(sorted(group))
        return out


def agreed(readouts: np.ndarray, heard: Heard, to_estimate: object) -> np.ndarray:
    """[n] the agreed estimate of every robot (NaN for a killed one): to_estimate of the mean
    of ``readouts`` (what each robot put into the agreement) over its surviving group, summed
    in robot-id order as the agents do."""
    out = np.full(len(heard.ids), np.nan)
    for group in heard.groups():
        order = sorted(group, key=lambda k: heard.ids[k])
        out[group] = to_estimate(float(np.mean([readouts[k] for k in order])))  # type: ignore[operator]
    return out


def gnn_states(
    model: object, heard: Heard, steps: int, rand: np.ndarray | None = None, size: int | None = None
) -> np.ndarray:
    """h(T) [n, H] of the numpy GNN (agent/model.py NumpyGNN) with the rounds' hearing masks:
    the message sum (or mean, over the neighbours heard) as agent/algorithms.gnn_step does."""
    m = model  # NumpyGNN; typed loosely so this module stays import-light
    deg = (np.asarray(heard.adjacency) > 0).sum(axis=1).astype(np.float64)
    h = m.initial_state(deg, rand, size=size if size is not None else len(heard.ids))  # type: ignore[attr-defined]
    mean = m.config.aggregation == "mean"  # type: ignore[attr-defined]
    alive_at = {heard.ids.index(r): t for r, t in heard.killed.items()}
    for t in range(steps):
        mask = heard.mask(t)
        op = mask / np.maximum(mask.sum(axis=1, keepdims=True), 1.0) if mean else mask
        new = m.update(op @ m.message(h), h)  # type: ignore[attr-defined]
        for k, r in alive_at.items():  # a dead robot's state stays as it was
            if t >= r:
                new[k] = h[k]
        h = new
    return h


def ball_sizes(heard: Heard, steps: int) -> np.ndarray:
    """s_1..s_T [n, T] of every robot under ``heard`` (agent/hops.py `Ball`, all at once)."""
    a = np.asarray(heard.adjacency) > 0
    n = len(heard.ids)
    ball = np.eye(n, dtype=bool)
    last = np.zeros((n, n, n), dtype=bool)  # last[i, j]: the ball i last heard from j
    ii, jj = np.nonzero(a)
    last[ii, jj, jj] = True  # {j} before j is heard
    dead_at = {heard.ids.index(r): t for r, t in heard.killed.items()}
    sizes = []
    for t in range(steps):
        ri, si = np.nonzero(heard.mask(t) > 0)
        last[ri, si] = ball[si]
        new = ball | last.any(axis=1)
        for k, r in dead_at.items():  # a dead robot runs no more rounds
            if t >= r:
                new[k] = ball[k]
        ball = new
        sizes.append(ball.sum(axis=1))
    return np.stack(sizes, axis=-1)


def gnn_readouts(
    model: object, heard: Heard, steps: int, rand: np.ndarray | None = None, size: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """([n] every robot's readout, [n] what it puts into the agreement: agent/model.py
    `agree_value`) after the model rounds under ``heard``, with its hop profile for a model
    that reads one."""
    from agent.hops import hop_features

    m = model  # NumpyGNN
    n = size if size is not None else len(heard.ids)
    h = gnn_states(m, heard, steps, rand, size=n)
    hops = None
    if m.uses_hops:  # type: ignore[attr-defined]
        deg = (np.asarray(heard.adjacency) > 0).sum(axis=1)
        hops = hop_features(ball_sizes(heard, steps), n, deg)
    local = np.asarray(m.readout_local(h, hops), dtype=np.float64)  # type: ignore[attr-defined]
    return local, np.asarray(m.agree_value(h, hops), dtype=np.float64)  # type: ignore[attr-defined]


def classical_run(
    algo: object, heard: Heard, starts: Sequence[float], history: bool = False
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The classical estimator (agent/classical.py PowerIteration.run_graph) under ``heard``;
    a moving team's degree bound starts from the union (as agent/moving.py's does), and a
    neighbour not heard counts with its last state only in a round that links it."""
    dead_at = {heard.ids.index(r): t for r, t in heard.killed.items()}
    run = algo.run_graph  # type: ignore[attr-defined]
    links_at = None if heard.rounds is None else heard.links
    return run(
        heard.adjacency, starts, history=history, heard=heard.mask, dead_at=dead_at,
        links_at=links_at,
    )  # fmt: skip


# long: the windows, each with h(0), the rounds' messages and the hop model's ball
def gnn_moving(
    model: object, heard: Heard, rounds: int, rand: np.ndarray | None = None,
    size: int | None = None,
) -> np.ndarray:  # fmt: skip
    """[rounds, n] every robot's round estimate (the readout of h after round t) of a learned
    model run in windows of its T rounds on a moving team (module docstring; agent/moving.py
    `Windowed`): estimates at t % T < T - 1 are partial, each window's last is its answer.
    No kills (a moving run takes no faults); drops and late robots through the masks."""
    from agent.hops import hop_features

    m = model  # NumpyGNN
    steps = int(m.config.steps)  # type: ignore[attr-defined]
    if rounds % steps:
        raise ValueError(f"{rounds} rounds are not whole windows of T = {steps}")
    if heard.killed:
        raise ValueError("a moving team's batch form takes no kills")
    n_ids = len(heard.ids)
    n = size if size is not None else n_ids
    mean = m.config.aggregation == "mean"  # type: ignore[attr-defined]
    out = np.empty((rounds, n_ids))
    for start in range(0, rounds, steps):
        a0 = heard.links(start) > 0  # my neighbours at the window's first round
        deg = a0.sum(axis=1).astype(np.float64)
        h = m.initial_state(deg, rand, size=n)  # type: ignore[attr-defined]
        ball = np.eye(n_ids, dtype=bool)
        last = np.zeros((n_ids, n_ids, n_ids), dtype=bool)  # last[i, j]: the ball i holds of j
        ii, jj = np.nonzero(a0)
        last[ii, jj, jj] = True
        sizes: list[np.ndarray] = []
        for k in range(steps):
            mask = heard.mask(start + k)
            op = mask / np.maximum(mask.sum(axis=1, keepdims=True), 1.0) if mean else mask
            h = m.update(op @ m.message(h), h)  # type: ignore[attr-defined]
            hops = None
            if m.uses_hops:  # type: ignore[attr-defined]
                ri, si = np.nonzero((mask > 0) & a0)  # Ball.hear: only the window's first
                last[ri, si] = ball[si]
                ball = ball | last.any(axis=1)
                sizes.append(ball.sum(axis=1))
                known = np.stack(sizes, axis=-1)
                pad = np.repeat(known[:, -1:], steps - len(sizes), axis=1)
                hops = hop_features(np.concatenate([known, pad], axis=1), n, deg)
            readout = m.readout_local(h, hops)  # type: ignore[attr-defined]
            out[start + k] = np.asarray(m.to_estimate(readout), dtype=np.float64)  # type: ignore[attr-defined]
    return out


def flood_moving(heard: Heard, rounds: int) -> np.ndarray:
    """[rounds, n] every robot's flood estimate after each round of a moving team (NaN where
    it has none; module docstring): as tests/agent/test_moving.py's lockstep and
    agent/moving.py run it, each robot hearing what ``heard.mask(t)`` lets through."""
    from agent.flood import EXPIRE_ROUNDS, LinkState

    if heard.rounds is None or heard.killed:
        raise ValueError("flood_moving takes a moving team's Heard (Heard.moving), no kills")
    ids = heard.ids
    union = np.asarray(heard.adjacency) > 0
    robots = {
        r: LinkState(r, [ids[j] for j in np.nonzero(union[i])[0]], EXPIRE_ROUNDS, team=ids)
        for i, r in enumerate(ids)
    }
    out = np.full((rounds, len(ids)), np.nan)
    for t in range(rounds):
        now = heard.links(t) > 0
        for i, r in enumerate(ids):
            robots[r].relink(t, [ids[j] for j in np.nonzero(now[i])[0]])
        msgs = {r: robots[r].message("sim", t) for r in ids}
        mask = heard.mask(t)
        for i, r in enumerate(ids):
            got = {ids[j]: msgs[ids[j]] for j in np.nonzero(mask[i] > 0)[0]}
            robots[r].step(t, got)
            est = robots[r].estimate
            out[t, i] = np.nan if est is None else est
    return out
