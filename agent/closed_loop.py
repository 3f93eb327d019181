"""A mission in batch, numpy only: every robot at once, round by round, and the metrics of a
run (a benchmark and the runtime's run summary both call `mission_metrics`).

Round r happens at t = r T (T = ``period_s``). In it, from the positions p(r):

1. the live robots' graph: links under the range R (agent/graphs.py `geometric_links`, the
   unit disk), weighted by w(d) (agent/radio.py `link_weight`); its connected components,
   each one's hop diameter (agent/bounds.py `hop_distances`) and weighted lambda_2 and unit
   Fiedler vector (agent/graphs.py `fiedler`);
2. each live robot's `Sense` (agent/control.py) under ``info="oracle"``: the exact weighted
   lambda_2 of the team, 0 when the live team is disconnected, and its Fiedler component in
   its own component, both from the graph of ``lag`` rounds before (the flood's delay: an
   int, or ``"diameter"``: D + 1 for D the hop diameter of the robot's component now); its
   linked neighbours' positions (this round's) and Fiedler components (as they hold them);
   and, when the estimate is 0, ``others``: the centroid of the last known positions (the
   last lagged graph that had them in its component) of the live robots outside its
   component;
3. each robot's velocity u_i (agent/control.py `Controller` of ``kind``, or any object with
   a ``velocity(sense)`` method given as ``kind``: a `VelocityLaw`, such as agent/policy.py's
   `LearnedController` or a recorder that labels what it sees), and p(r + 1) = p(r) + T u.

Faults: ``kill={robot: round}`` stops a robot and removes it from the team from that round
on (its position stays where it died); ``drop`` is the probability (seeded by ``seed``) that
a robot does not hear a given linked neighbour in a round: it then uses the last position
and Fiedler component it heard from it (none yet: the neighbour is left out). Drops touch
the neighbours' messages only, not the estimate.

`mission_metrics` takes plain arrays (positions [rounds, n, 2], goals, the range, the
period, the tolerance, ``alive`` [rounds, n]): the fraction of rounds whose live team is
connected (unit disk), the least true lambda_2, the longest run of disconnected rounds, each
robot's first time within the tolerance of its goal and the team's (the first round every
live robot is within it at once; None if never), the fraction of the robots alive at the end
that reached their goal, and each robot's path length (the sum of its steps).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from agent.bounds import hop_distances
from agent.control import Controller, ControlParams, Sense, integrate
from agent.graphs import fiedler, geometric_links, lambda2
from agent.radio import link_lengths, link_weight

INFOS = ("oracle",)


class VelocityLaw(Protocol):
    """What `closed_loop` runs each robot with: a velocity from a `Sense`."""

    def velocity(self, sense: Sense) -> np.ndarray: ...


@dataclass(frozen=True)
class View:
    """The live team's graph of one round (module docstring, step 1)."""

    positions: np.ndarray  # [n, 2]
    alive: np.ndarray  # [n] bool
    component: np.ndarray  # [n] int: the least index of the robot's component; -1 dead
    diameter: np.ndarray  # [n] int: the hop diameter of the robot's component
    fiedler: np.ndarray  # [n]: the robot's entry of its component's unit Fiedler vector
    weighted: float  # the live team's weighted lambda_2, 0.0 when disconnected
    unweighted: float  # the live team's lambda_2 under the unit disk, 0.0 when disconnected

    @property
    def connected(self) -> bool:
        live = self.component[self.alive]
        return len(live) > 0 and bool((live == live[0]).all())


def view_of(pos: np.ndarray, alive: np.ndarray, radius: float) -> View:
    """Step 1 of the module docstring for positions [n, 2] and the live robots ``alive``."""
    n = len(pos)
    live = np.flatnonzero(alive)
    adj = geometric_links(pos[live], radius)
    weights = np.where(adj, link_weight(link_lengths(pos[live]), radius), 0.0)
    dist = hop_distances(adj)
    component, diameter, vector = np.full(n, -1), np.zeros(n, int), np.zeros(n)
    for k, i in enumerate(live):
        if component[i] >= 0:
            continue
        members = np.flatnonzero(dist[k] >= 0)
        component[live[members]] = i
        diameter[live[members]] = int(dist[np.ix_(members, members)].max())
        vector[live[members]] = fiedler(weights[np.ix_(members, members)])[1]
    return View(
        positions=pos.copy(), alive=alive.copy(), component=component, diameter=diameter,
        fiedler=vector, weighted=fiedler(weights)[0] if len(live) else 0.0,
        unweighted=lambda2(adj) if len(live) else 0.0,
    )  # fmt: skip


@dataclass(frozen=True)
class ClosedLoop:
    """A batch run: what every robot did in every round."""

    period_s: float
    positions: np.ndarray  # [rounds, n, 2]: where each robot was at round r
    velocities: np.ndarray  # [rounds, n, 2]: its velocity over round r
    alive: np.ndarray  # [rounds, n] bool
    estimates: np.ndarray  # [rounds, n]: the estimate it used (nan: dead)
    lambda2: np.ndarray  # [rounds]: the live team's true lambda_2 (unit disk)
    weighted: np.ndarray  # [rounds]: the live team's true weighted lambda_2

    @property
    def rounds(self) -> int:
        return len(self.positions)


class _Loop:
    """The state carried between rounds: past views, what each robot heard and knows."""

    def __init__(self, n: int, radius: float, drop: float, seed: int) -> None:
        self.radius, self.drop = radius, drop
        self.rng = np.random.default_rng(seed)
        self.views: list[View] = []
        self.known = np.full((n, n, 2), np.nan)  # [i, j]: where i last knew j to be
        self.heard_pos = np.zeros((n, n, 2))
        self.heard_f = np.zeros((n, n))
        self.heard = np.zeros((n, n), dtype=bool)  # i has heard j at least once

    def lagged(self, i: int, lag: int | str) -> View:
        """The view robot i's information comes from this round (the last view is now)."""
        now = self.views[-1]
        rounds = int(now.diameter[i]) + 1 if lag == "diameter" else int(lag)
        return self.views[max(0, len(self.views) - 1 - rounds)]

    def hear(self, links: np.ndarray, pos: np.ndarray, sent: np.ndarray) -> None:
        """Each linked pair's message, dropped with probability ``drop``."""
        got = links & (self.rng.random(links.shape) >= self.drop)
        rows, cols = np.nonzero(got)
        self.heard_pos[rows, cols] = pos[cols]
        self.heard_f[rows, cols] = sent[cols]
        self.heard |= got

    def sense(self, i: int, view: View, links: np.ndarray, pos: np.ndarray, goal: np.ndarray,
              ids: Sequence[str]) -> Sense:  # fmt: skip
        """Robot i's Sense this round from its lagged ``view`` (module docstring, step 2)."""
        same = view.alive & (view.component == view.component[i])
        self.known[i, same] = view.positions[same]
        estimate = view.weighted if view.connected else 0.0
        others = None
        if estimate == 0.0:
            away = view.alive & ~same & ~np.isnan(self.known[i, :, 0])
            others = self.known[i, away].mean(axis=0) if away.any() else None
        nbrs = np.flatnonzero(links[i] & self.heard[i]).tolist()
        return Sense(
            position=pos[i], goal=goal, estimate=estimate, fiedler=float(view.fiedler[i]),
            neighbors={ids[j]: (self.heard_pos[i, j], float(self.heard_f[i, j])) for j in nbrs},
            others=others,
        )  # fmt: skip


def closed_loop(
    starts: np.ndarray, goals: np.ndarray, radius: float, speed: float,
    kind: str | VelocityLaw, rounds: int, period_s: float = 0.2,
    params: ControlParams | None = None,
    info: str = "oracle", lag: int | str = 0, kill: Mapping[int, int] | None = None,
    drop: float = 0.0, seed: int = 0,
) -> ClosedLoop:  # fmt: skip
    """Rounds 0..``rounds`` - 1 of the team from ``starts`` [n, 2] to ``goals`` under the
    ``kind`` controller, a name of agent/control.py or a `VelocityLaw` (module docstring;
    ``params`` then unused)."""
    if info not in INFOS:
        raise ValueError(f"info must be one of {INFOS}, not {info!r}")
    if lag != "diameter" and not (isinstance(lag, int) and lag >= 0):
        raise ValueError(f"lag must be rounds >= 0 or 'diameter', not {lag!r}")
    if not 0.0 <= drop < 1.0:
        raise ValueError(f"drop must be a probability in [0, 1), not {drop!r}")
    goals = np.asarray(goals, dtype=np.float64)
    pos = np.asarray(starts, dtype=np.float64).copy()
    n = len(pos)
    ids = [str(i) for i in range(n)]
    dies = np.array([(kill or {}).get(i, rounds + 1) for i in range(n)])
    ctrl: VelocityLaw = (
        Controller(kind, radius, speed, params or ControlParams(), period=period_s)
        if isinstance(kind, str)
        else kind
    )
    state = _Loop(n, radius, drop, seed)
    out_p, out_v = np.zeros((rounds, n, 2)), np.zeros((rounds, n, 2))
    out_a = np.arange(rounds)[:, None] < dies[None, :]
    out_e, lam, wlam = np.full((rounds, n), np.nan), np.zeros(rounds), np.zeros(rounds)
    for r in range(rounds):
        alive = out_a[r]
        state.views.append(view_of(pos, alive, radius))
        lam[r], wlam[r] = state.views[-1].unweighted, state.views[-1].weighted
        links = geometric_links(pos, radius) & alive[:, None] & alive[None, :]
        used = {int(i): state.lagged(int(i), lag) for i in np.flatnonzero(alive)}
        sent = np.array([used[i].fiedler[i] if i in used else 0.0 for i in range(n)])
        state.hear(links, pos, sent)
        vel = np.zeros((n, 2))
        for i, view in used.items():
            sense = state.sense(i, view, links, pos, goals[i], ids)
            out_e[r, i] = sense.estimate
            vel[i] = ctrl.velocity(sense)
        out_p[r], out_v[r] = pos, vel
        pos = integrate(pos, vel, period_s)
    return ClosedLoop(period_s, out_p, out_v, out_a, out_e, lam, wlam)


@dataclass(frozen=True)
class MissionMetrics:
    """How a run went (module docstring); times in seconds, None if never."""

    rounds: int
    connected_fraction: float  # of the rounds, those whose live team is connected
    min_lambda2: float  # the least true lambda_2 (unit disk) over the rounds
    longest_disconnected: int  # the most consecutive rounds disconnected
    robot_goal_times: tuple[float | None, ...]  # each robot's first time within the tolerance
    goal_time: float | None  # the first time every live robot is within it at once
    reached_fraction: float  # of the robots alive at the end, those that reached their goal
    path_lengths: tuple[float, ...]  # each robot's, the sum of its steps
    mean_path: float
    max_path: float


def mission_metrics(
    positions: np.ndarray, goals: np.ndarray, radius: float, period_s: float,
    tolerance: float, alive: np.ndarray | None = None,
) -> MissionMetrics:  # fmt: skip
    """The metrics of positions [rounds, n, 2] against ``goals`` [n, 2] (module docstring)."""
    pos = np.asarray(positions, dtype=np.float64)
    rounds, n = pos.shape[:2]
    live = np.ones((rounds, n), bool) if alive is None else np.asarray(alive, dtype=bool)
    lam = np.array([lambda2(geometric_links(pos[r][live[r]], radius)) for r in range(rounds)])
    down = lam == 0.0
    longest = run = 0
    for d in down:
        run = run + 1 if d else 0
        longest = max(longest, run)
    near = np.linalg.norm(pos - np.asarray(goals)[None], axis=2) <= tolerance
    first = [np.flatnonzero(near[:, i]) for i in range(n)]
    robot_times = tuple(float(f[0] * period_s) if len(f) else None for f in first)
    team = np.flatnonzero((near | ~live).all(axis=1) & live.any(axis=1))
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=2).sum(axis=0)
    end = live[-1]
    reached = [robot_times[i] is not None for i in range(n) if end[i]]
    return MissionMetrics(
        rounds=rounds, connected_fraction=float(np.mean(~down)), min_lambda2=float(lam.min()),
        longest_disconnected=longest, robot_goal_times=robot_times,
        goal_time=float(team[0] * period_s) if len(team) else None,
        reached_fraction=float(np.mean(reached)) if reached else 0.0,
        path_lengths=tuple(steps.tolist()), mean_path=float(steps.mean()),
        max_path=float(steps.max()),
    )  # fmt: skip
