"""The classical estimator: distributed power iteration, run by the same agent over the same rounds.

No training and no weights: every robot iterates on the Perron matrix ``W = I - eps L`` of the
team's Laplacian and reads lambda_2 off the decay of its neighbourhood's Laplacian values. It
follows the discrete-time power-iteration estimators of

* P. Yang, R. A. Freeman, G. J. Gordon, K. M. Lynch, S. S. Srinivasa, R. Sukthankar,
  "Decentralized estimation and control of graph connectivity for mobile sensor networks",
  Automatica 46(2), 390-396, 2010 (power iteration on a deflated ``I - eps L``), and
* R. Aragues, G. Shi, D. V. Dimarogonas, C. Sagues, K. H. Johansson, Y. Mezouar,
  "Distributed algebraic connectivity estimation for undirected graphs with upper and lower
  bounds", Automatica 50(12), 3253-3259, 2014 (local per-robot estimates of the same
  iteration, no inner consensus loops).

Both need the iterate kept orthogonal to the all-ones vector 1 (deflation), which they do with
an average-consensus estimate of the mean. Here deflation is not needed at all: the estimate
is read from ``g = L x``, and L annihilates 1, so a mean component of x (the start's, or one a
dropped message or a dead robot leaves behind) never reaches the estimate. That keeps the
estimator exact without inner consensus rounds, and robust to one-off faults.

Robot i keeps ``h_i = [x_i, g_i(t-1), g_i(t-2), m_i, e_i, r_i, z_i]`` and sends it in every
round t (the ``state`` message's h, dimension ``DIM`` = 7). Round t, having heard the set H_i(t)
of its neighbours, with U_i(t) = H plus the live neighbours not heard this round (late, or their
state dropped) that it has heard before, whose x_j, m_j and z_j are the last ones heard from
them (a dead neighbour is left out: the team is then the survivors), and w_ij in [0, 1] the
round's link weights (``weights``, agent/radio.py `link_weight`; none given: every w_ij = 1,
the unweighted Laplacian, bit for bit)::

    g_i(t)   = sum_{j in U} w_ij (x_i(t) - x_j)                     # (L_w x(t))_i
    eps_ij   = 1 / min(n, 2 max(m_i, m_j))                          # symmetric step per link
    x_i(t+1) = x_i(t) - sum_{j in U} eps_ij w_ij (x_i(t) - x_j)     # x(t+1) = W x(t)
    mu_i     = 1 - e_i / min(n, 2 m_i)  (1 before an estimate)     # g's expected decay
    z_i      = mu_i^2 (z_i - sum_U eps_ij w_ij (z_i - z_j)) + g_i(t)^2 - mu_i^2 g_i(t-1)^2
    m_i      = max(m_i, max_{j in H} m_j)                           # max-consensus on degree
    N        = H u {i};  a_j = g_j(t-2), b_j = g_j(t-1)            # from the messages
    r_i      = (1 - sum_N a_j b_j / sum_N a_j^2) / eps_i,  eps_i = 1 / min(n, 2 m_i)
    e_i      = (1 - SMOOTH) e_i + SMOOTH r_i     (SMOOTH = 0.3), but e_i = r_i the first
               time and when |r_i - r_i(previous)| <= STABLE r_i (STABLE = 1e-4)
    v_i      = g_i(t) / sqrt(n z_i)                                 # `fiedler`

The weights are in [0, 1], so lambda_max(L_w) <= 2 max weighted degree <= 2 max degree: the
unweighted step bound still holds. **The Fiedler component** v_i (robots that act need it:
the gradient of lambda_2 in robot i's position is sum_j w'(d_ij) (v_i - v_j)^2 (p_i - p_j) /
d_ij, so the v's of neighbours must come from one vector, of unit norm): the direction is
``g = L_w x``, already deflated (L_w annihilates 1, so sum_i g_i = 0 whatever mean x keeps)
and one vector for all robots (sign included), tending to lambda_2 c v (c: x's Fiedler part).
Its norm ||g||^2 = n avg(g^2) is a team-wide quantity; z_i tracks avg(g^2) by dynamic average
consensus (Zhu and Martinez 2010; Yang et al. 2010 track avg(x) and avg(x^2) the same way)
with forgetting factor mu^2: g decays like mu_2^t, so a plain tracker of g^2 would have its
error grow against its signal; with mu_i = 1 - eps lambda_2 the innovation g(t)^2 - mu^2
g(t-1)^2 vanishes once g is on the Fiedler vector, and sum z - sum g^2 contracts by mu^2 a
round. `fiedler(h)` is None before the robot has an estimate e_i (round 2), without the team
size, and while z_i <= 0.

What this does not do (benchmarks/classical_fiedler.py, docs/classical.md): the iterate x is
not deflated itself; it keeps its mean, so after about 37 / (eps lambda_2) rounds (float64's
1e-16 against that mean) g is rounding noise, e_i stays as it was (the FLOOR rule below) and v
is noise. Deflating x by consensus was tried and measured worse: an average-consensus
estimate of mean(x) mixes at the rate the iterate decays (both 1 - eps lambda_2), so its
error is of the size of what it should remove; Yang et al.'s coupled deflation and
normalisation (x fed back with y ~ avg(x), z ~ avg(x^2)) left the mean at 0.2-1 of the norm
after 1,000 rounds on the weighted teams of the benchmark, whose lambda_2 is often 1e-3 to
1e-5 (a link near the range has a weight near 0).

Why the last x of a missing neighbour, not nothing, and why the average: leaving a term out
makes that round's W asymmetric and injects a perturbation into every mode. Measured on
10-robot teams (`python -m trainer sweep --axis drop --count 20`), median error with 5 % / 10 %
of the states dropped: 29 % / 78 % with the term left out, 11 % / 25 % with the last value,
8 % / 16 % with the last value and SMOOTH = 0.3 (0.1: 7 % / 13 %, but twice the rounds to
converge on ring10 and grid3x3).

(``e_i`` stays as it was before round 2, and when ``sum_N a_j^2`` is below ``TINY``
or below ``FLOOR^2 sum_N x_j(t)^2``; clamped at 0). The second rule is float64's floor: x keeps
the constant part it started with (L does not see it), its other parts decay, and once they are
1e-8 of it the differences in g are rounding noise; the estimate is then converged to about
1e-7 and stays as it was. Start: ``x_i(0) = u_i - 1/2`` with u_i the robot's hash-derived
uniform value (agent/inputs.py, tag ``l2gnn-power-start``), ``m_i(0)`` its degree,
``g(-1) = g(-2) = 0``, ``e_i = -1`` (none yet). ``n`` is the team size (``--team-size``); without
it the bound is ``2 m_i`` alone.

Why it works: lambda_max(L) <= min(n, 2 max degree), so once the max-consensus has reached
every robot (after a diameter's worth of rounds; before that eps_ij differs per link but stays
symmetric, so W stays symmetric with eigenvalues in [0, 1], and those rounds only shape the
start) the step is one eps for all, W's largest eigenvalue on the complement of 1 is
1 - eps lambda_2, ``g(t+1) = W g(t)``, and the neighbourhood ratio
``<g(t-2), g(t-1)>_N / <g(t-2), g(t-2)>_N`` tends to 1 - eps lambda_2 at every robot whose
neighbourhood is not on the Fiedler vector's nodal set. The error falls like
``((1 - eps lambda_3) / (1 - eps lambda_2))^t``: fast when lambda_3 is far from lambda_2 and
eps lambda is not small (small teams), slow on big sparse teams (docs/classical.md has the
rounds it needs).

The agreed team estimate is the agreement's mean of the robots' final e_i (agent/runtime.py,
the same flooding as the learned models). A robot that never hears anyone keeps e = -1 and
reports 0 (alone, its team is disconnected).

`PowerIteration.run_graph` is the batch form (all robots at once, numpy), the reference the
distributed run is tested against.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import numpy as np

from agent.config import CLASSICAL_MIN_ROUNDS, CLASSICAL_ROUNDS
from agent.inputs import uniform

DIM = 7
START_TAG = "l2gnn-power-start"
#: the rounds `--estimator classical` runs by default (declared in agent/config.py): every
#: robot's estimate on the shipped rgg10, ring10 and grid3x3 is then within 1 % of lambda_2
#: (docs/classical.md, tests/agent/test_classical.py); the first estimate comes at the end of
#: round 2, so at least MIN_ROUNDS = 3
DEFAULT_ROUNDS, MIN_ROUNDS = CLASSICAL_ROUNDS, CLASSICAL_MIN_ROUNDS
TINY = 1e-250  # below this the decay ratio is not trusted (underflow)
#: below this |g| / |x| over the neighbourhood, g is at float64's precision floor (x has kept a
#: constant part the estimate cannot see, and the part it reads has decayed): keep the estimate
FLOOR = 1e-8
#: weight of a round's ratio in the estimate (an exponential average: one dropped or late
#: state perturbs a round's ratio; measured in docs/classical.md)
SMOOTH = 0.3
#: ... unless it agrees with the previous round's ratio to this (converged, no fault in the
#: way): then it is the estimate, so the average's memory of early rounds does not linger
STABLE = 1e-4
X, G1, G2, M, E, R, Z = range(DIM)
Weights = Mapping[str, float]  # neighbour id -> w_ij in [0, 1] for this round


def _smooth(e: float, previous: float, raw: float) -> float:
    """The estimate after a round whose ratio gave ``raw`` (module docstring)."""
    if e < 0 or abs(raw - previous) <= STABLE * raw:
        return raw
    return (1.0 - SMOOTH) * e + SMOOTH * raw


def _weight(weights: Weights, robot: str) -> float:
    """w_ij of neighbour ``robot``, which must be in ``weights`` and in [0, 1]."""
    if robot not in weights:
        raise ValueError(f"no link weight for neighbour {robot!r}")
    w = float(weights[robot])
    if not 0.0 <= w <= 1.0:
        raise ValueError(f"link weight of {robot!r} is {w}, not in [0, 1]")
    return w


def _decay(e: np.ndarray | float, bound: np.ndarray | float) -> np.ndarray | float:
    """mu = 1 - e / bound: the expected per-round decay of g (1 before an estimate)."""
    e = np.asarray(e, dtype=np.float64)
    return np.where(e < 0, 1.0, np.clip(1.0 - e / np.asarray(bound), 0.0, 1.0))


def _track(zmix: Any, g: Any, g_prev: Any, e: Any, bound: Any) -> Any:
    """z(t+1) = mu^2 (W z)_i + g(t)^2 - mu^2 g(t-1)^2: the dynamic average consensus of g^2
    with forgetting factor mu^2, the decay g is expected to have (module docstring)."""
    mu2 = _decay(e, bound) ** 2
    out = mu2 * zmix + g * g - mu2 * g_prev * g_prev
    return float(out) if np.ndim(out) == 0 else out


def start_value(seed: int, robot: str) -> float:
    """x_i(0): the robot's uniform value of tag ``l2gnn-power-start``, minus 1/2."""
    return uniform(START_TAG, seed, robot) - 0.5


class PowerIteration:
    """The per-robot step functions (the agent's) and their batch form (tests, sweeps)."""

    name = "classical"
    readout = "local"
    hidden_size = DIM
    agreeable = True
    envelope = None  # no training envelope: it works on any connected team

    def __init__(self, rounds: int = DEFAULT_ROUNDS, team_size: int | None = None) -> None:
        if rounds < MIN_ROUNDS:
            raise ValueError(f"the classical estimator needs at least {MIN_ROUNDS} rounds")
        self.steps = int(rounds)
        self.team_size = team_size
        self._last: dict[str, tuple[float, float, float]] = {}  # neighbour -> last (x, m, z)
        #: this round's link weights (neighbour -> w_ij), used by `step` when it is given
        #: none; None: every link weight 1 (the unweighted Laplacian)
        self.weights: Weights | None = None

    def _bound(self, m: np.ndarray | float) -> np.ndarray | float:
        bound = 2.0 * np.asarray(m, dtype=np.float64)
        if self.team_size is not None:
            bound = np.minimum(bound, float(self.team_size))
        return np.maximum(bound, 1.0)

    def initial_state(self, degree: float, seed: int, robot: str) -> np.ndarray:
        h = np.zeros(DIM)
        h[X], h[M], h[E], h[R] = start_value(seed, robot), float(degree), -1.0, -1.0
        return h

    def step(
        self,
        h: np.ndarray,
        heard: Mapping[str, np.ndarray],
        absent: Iterable[str] = (),
        *,
        weights: Weights | None = None,
    ) -> np.ndarray:
        """One round for one robot: h(t+1) from h(t), the neighbours' h(t) heard, and the
        live neighbours not heard (``absent``: late, or their state dropped), which count
        with the last x, m and z heard from them. ``weights`` (default: the attribute
        ``self.weights``; None: every link 1): this round's w_ij of every neighbour used
        (module docstring)."""
        w_of = self.weights if weights is None else weights
        out = h.copy()
        x = h[X]
        for n in heard:
            self._last[n] = (float(heard[n][X]), float(heard[n][M]), float(heard[n][Z]))
        used = sorted(set(heard) | {n for n in absent if n in self._last})
        xs = [self._last[n] for n in used]
        ws = [1.0] * len(used) if w_of is None else [_weight(w_of, n) for n in used]
        diffs = [w * (x - xj) for w, (xj, _, _) in zip(ws, xs, strict=True)]
        g = float(sum(diffs)) if diffs else 0.0
        eps = [1.0 / self._bound(max(h[M], mj)) for _, mj, _ in xs]
        out[X] = x - float(sum(e * d for e, d in zip(eps, diffs, strict=True)))
        others = [heard[n] for n in sorted(heard)]
        out[M] = max([h[M], *(o[M] for o in others)])
        out[G1], out[G2] = g, h[G1]
        zmix = h[Z] - sum(e * w * (h[Z] - zj) for e, w, (_, _, zj) in zip(eps, ws, xs, strict=True))
        out[Z] = _track(zmix, g, h[G1], h[E], float(self._bound(h[M])))
        num = h[G2] * h[G1] + sum(o[G2] * o[G1] for o in others)
        den = h[G2] * h[G2] + sum(o[G2] * o[G2] for o in others)
        size = x * x + sum(o[X] * o[X] for o in others)
        if den > TINY and den > FLOOR * FLOOR * size:
            raw = max(0.0, (1.0 - num / den) * self._bound(out[M]))
            out[E] = _smooth(h[E], h[R], raw)
            out[R] = raw
        return out

    def round_estimate(self, t: int, h: np.ndarray) -> float | None:
        """The robot's estimate after round t (None until it has one)."""
        return None if h[E] < 0 else float(h[E])

    def fiedler(self, h: np.ndarray) -> float | None:
        """My component v_i of the unit Fiedler vector after the rounds so far: g_i / sqrt(n
        z_i) (module docstring), None before the robot has a lambda_2 estimate, without the
        team size, or while z_i is not positive. The sign is the shared iterate's."""
        if h[E] < 0 or not self.team_size or not h[Z] > TINY:
            return None
        return float(h[G1] / np.sqrt(self.team_size * h[Z]))

    def estimate_local(self, h: np.ndarray) -> float:
        """The robot's final estimate (0 for a robot that never had a signal: alone)."""
        return max(0.0, float(h[E]))

    readout_local = estimate_local  # the agreement pools the local estimates
    agree_value = estimate_local

    @staticmethod
    def to_estimate(mean: float) -> float:
        return float(mean)

    def run_graph(
        self,
        adjacency: np.ndarray,
        starts: Sequence[float] | np.ndarray,
        history: bool = False,
        heard: Callable[[int], np.ndarray] | None = None,
        dead_at: Mapping[int, int] | None = None,
        links_at: Callable[[int], np.ndarray] | None = None,
        fiedler: bool = False,
    ) -> Any:
        """All robots of one graph at once: the final per-robot estimates [n], and with
        ``history`` also every round's [T, n] (NaN before a robot has one); with ``fiedler``
        also the final `fiedler` components [n] (NaN where None) last.

        ``adjacency``: the links, 0/1 or weighted (w_ij in [0, 1], 0: no link; a link's
        weight is its value). ``starts``: x(0) in row order (`start_value` of each robot's
        id). ``heard(t)``: the [n, n] 0/1 matrix of who hears whom in round t (rows:
        receivers; default: every link); ``dead_at``: row -> the round a robot dies at (its
        state stays as it was; its estimate is NaN). ``links_at(t)``: a moving team's links
        of round t [n, n], 0/1 or weighted (a live neighbour not heard counts with its last
        x, m and z only while linked; default: every round ``adjacency``'s, whose degrees are
        the degree bound's start in any case). agent/simulate.py builds them from a fault
        description."""
        a = np.asarray(adjacency, dtype=np.float64)
        n = a.shape[0]
        x = np.asarray(starts, dtype=np.float64).copy()
        m = (a > 0).sum(axis=1).astype(np.float64)
        g1, g2, z = np.zeros(n), np.zeros(n), np.zeros(n)
        e, r_prev = np.full(n, -1.0), np.full(n, -1.0)
        dead_at = dict(dead_at or {})
        rows = []
        last = np.zeros((3, n, n))  # the last x, m, z heard [., receiver, sender]
        known = np.zeros((n, n), dtype=bool)  # the receiver has heard the sender before
        for t in range(self.steps):
            now = a if links_at is None else np.asarray(links_at(t), dtype=np.float64)
            mask = (a > 0).astype(np.float64) if heard is None else heard(t)
            live = np.array([dead_at.get(k, self.steps) > t for k in range(n)])
            got = mask > 0
            last = np.where(got[None], np.stack([x, m, z])[:, None, :], last)
            known |= got
            # a live neighbour not heard counts with its last state (never a dead one)
            use = got | (known & (now > 0) & live[None, :])
            weight = np.where(use, np.where(now > 0, now, 1.0), 0.0)
            g, new_x, new_z = self._power_step(x, m, z, g1, e, last, weight)
            heard_m = np.where(got, m[None, :], -np.inf).max(axis=1, initial=-np.inf)
            new_m = np.maximum(m, heard_m)
            new_e, r_prev = self._estimate_step(mask + np.eye(n), x, g1, g2, new_m, e, r_prev, live)
            x, z = np.where(live, new_x, x), np.where(live, new_z, z)
            m = np.where(live, new_m, m)
            g1, g2 = np.where(live, g, g1), np.where(live, g1, g2)
            e = new_e
            if history:
                rows.append(np.where((e < 0) | ~live, np.nan, e))
        final = np.maximum(e, 0.0)
        final[list(dead_at)] = np.nan
        out: tuple[np.ndarray, ...] = (final,) + ((np.array(rows),) if history else ())
        if fiedler:
            out += (self._fiedler_batch(g1, z, e, dead_at),)
        return out if len(out) > 1 else final

    def _fiedler_batch(
        self, g: np.ndarray, z: np.ndarray, e: np.ndarray, dead_at: Mapping[int, int]
    ) -> np.ndarray:
        """`fiedler` of every robot (NaN where it is None, and for the dead)."""
        ok = (e >= 0) & (z > TINY) & bool(self.team_size)
        v = np.where(ok, g / np.sqrt(float(self.team_size or 1) * np.where(ok, z, 1.0)), np.nan)
        v[list(dead_at)] = np.nan
        return v

    def _power_step(
        self,
        x: np.ndarray,
        m: np.ndarray,
        z: np.ndarray,
        g_prev: np.ndarray,
        e: np.ndarray,
        last: np.ndarray,
        weight: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """`run_graph`'s g = L_w x, x(t+1) = W x(t) and z(t+1) of every robot, over the
        [receiver, sender] link weights ``weight`` (0: not used) with the senders' last x,
        m and z (``last``)."""
        used = weight > 0
        diff = np.where(used, weight * (x[:, None] - last[0]), 0.0)
        eps = 1.0 / self._bound(np.maximum(m[:, None], last[1]))
        zmix = z - np.where(used, eps * weight * (z[:, None] - last[2]), 0.0).sum(axis=1)
        g = diff.sum(axis=1)
        return g, x - (eps * diff).sum(axis=1), _track(zmix, g, g_prev, e, self._bound(m))

    def _estimate_step(
        self,
        closed: np.ndarray,
        x: np.ndarray,
        g1: np.ndarray,
        g2: np.ndarray,
        m: np.ndarray,
        e: np.ndarray,
        r_prev: np.ndarray,
        live: np.ndarray,
    ) -> tuple[np.ndarray, np.ndarray]:
        """`run_graph`'s estimate of every robot from its closed neighbourhood (``closed``:
        who hears whom plus itself): the new e and r (unchanged where there is no signal)."""
        num, den, size = closed @ (g2 * g1), closed @ (g2 * g2), closed @ (x * x)
        ok = (den > TINY) & (den > FLOOR * FLOOR * size) & live
        ratio = num / np.where(ok, den, 1.0)
        raw = np.maximum(0.0, (1.0 - ratio) * self._bound(m))
        stable = (e < 0) | (np.abs(raw - r_prev) <= STABLE * raw)
        smoothed = np.where(stable, raw, (1.0 - SMOOTH) * e + SMOOTH * raw)
        return np.where(ok, smoothed, e), np.where(ok & live, raw, r_prev)
