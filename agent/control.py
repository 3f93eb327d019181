"""Robots that act, numpy only: the velocity a robot's controller computes each round from its
own state and its neighbours' messages, and the single integrator that moves it.

Each robot i is a single integrator p_i' = u_i with a speed limit V (``speed_max``): a
round of period T moves it by T u_i (`integrate`), and every velocity is saturated,
sat(u) = u min(1, V / |u|). Two controllers (`Controller`, ``kind``):

**goal** (the control experiment): straight to the goal, a saturated proportional law,

    u_goal = sat(k (g_i - p_i)),          k = ``goal_gain`` (1/s).

**connectivity**: goal attraction plus the ascent of the weighted algebraic connectivity.
The team's links weigh w(d) (agent/radio.py `link_weight`: 1 up to R/2, smoothstep down to
0 at the range R), L = diag(W 1) - W and lambda_2 = v' L v = sum_{i<j} w(d_ij) (v_i - v_j)^2
for the unit Fiedler vector v (agent/graphs.py `fiedler`). For a simple lambda_2 its
derivative with respect to robot i's position only involves i's links (Yang et al. 2010,
Sabattini et al. 2013):

    dlambda_2/dp_i = sum_{j in N_i} w'(d_ij) (v_i - v_j)^2 (p_i - p_j) / d_ij

(w' <= 0: agent/radio.py `link_weight_slope`), computed here from my own Fiedler component
and position and my neighbours' (their messages), never from any truth. With the team's
estimate lambda (``estimate``: my estimate of the weighted lambda_2), the floor eps
(``floor``) and the threshold lambda* (``threshold``, eps < lambda*), the law is

    u_i = sat( s(lambda) u_goal + c(lambda) dlambda_2/dp_i ),
    s(lambda) = clip((lambda - eps) / (lambda* - eps), 0, 1),
    c(lambda) = k_c (1 / sinh^2(lambda - eps) - 1 / sinh^2(lambda* - eps)),  eps < lambda < lambda*,

c = 0 at and above lambda* (the connectivity term is off: robots go to their goals), and at
or below eps (but > 0) the robot ascends lambda_2 alone at full speed, V g / |g| (g the
gradient). c is minus the derivative of Sabattini's potential coth(lambda - eps), shifted to
vanish at lambda*, so the law is continuous at the threshold and its gain grows without
bound toward the floor; s fades the goal term linearly from lambda* to eps, so that near the
floor robots only ascend lambda_2 (k_c = ``conn_gain``). Every robot holds the same team
estimate, so the whole team slows down together as lambda_2 falls.

**Reconnection**: at estimate 0 (the team is disconnected: its lambda_2 is 0 and the gradient
of the disconnected graph says nothing about the lost links) the robot goes at full speed
toward ``others``, the centroid of the last known positions of the robots it knows of but
cannot reach, until it is linked to them again (its estimate > 0). Why this brings a split
team back: with the same last known positions, component A's target is

    c_others = (n c - n_A c_A) / (n - n_A),

which lies on the line from A's centroid c_A through the team's centroid c, beyond it: every
component heads through the team's (last known) centroid, so the components close on one
point and meet (a rendezvous), a cut-vertex robot's death included (its own position is no
longer counted: it is no longer in the team). Limits: the positions are last known, not
current; components that learnt different ones aim at different points (they still move
toward each other's past, but may pass); a robot at its target stops (within
``goal_tolerance``) and waits, so two components whose targets are both empty space can stop
short of each other; the goals are ignored until the team is linked again; nothing avoids
collisions; and without ``others`` (no other robot known) the robot holds still.

**The link guard** (below the threshold). The Fiedler vector a robot holds is ``lag``
rounds old, and the first-order fall of lambda_2 it predicts, sum_i g_i' u_i, is a sum of
large terms of both signs that a stale v gets wrong (it can even get the sign wrong while the
team pulls apart). So below lambda* every robot also keeps each of its falling links (d_ij
between R/2 and R, w' < 0) from weakening faster than a relative rate a: its own share of the
stretching is bounded,

    e_ij' u_i <= a w(d_ij) / (2 |w'(d_ij)|),   e_ij = (p_i - p_j) / d_ij,   a = alpha s(lambda),

(alpha = ``fall_rate``), so that with both ends doing so d ln w_ij / dt >= -a for every link.
Then L(t + h) >= e^(-a h) L(t) in the Loewner order (every weight is at least e^(-a h) times
what it was, new links only add), hence lambda_2(t + h) >= e^(-a h) lambda_2(t) whatever the
Fiedler vector: the bound needs no v, only the robot's own links, so staleness cannot break
it. Once engaged, lambda_2 only decays, at most exponentially, and not at all while the
estimate is at or below the floor (a = 0); in rounds of period T the bound holds to first
order in T. u is changed least toward the half-planes (a few projections on the most
violated one) and, if one is still violated, scaled down (0 meets them all); the speed
saturation keeps them.

A robot with no estimate yet (``None``) holds still under connectivity control: moving
before the team's lambda_2 is known could break a link unseen.

**The margin for the lag.** An estimate is ``lag`` rounds old (the exact flood estimator
needs D + 1 rounds, D the team's hop diameter), so above the threshold the team moves freely
on an estimate that may already be too high: lambda_2 may fall by up to rho (D + 2) T (one
more round for the reaction; rho the fastest fall of the weighted lambda_2 per second, at full
speed) before the guard and the ascent engage. The rule:

    lambda* >= eps + rho (D + 2) T

leaves the team above the floor when they engage; with the guard, lambda* >= rho (D + 2) T
is enough not to disconnect (lambda_2 is still > 0 when the guard engages, and from then on
it only decays exponentially). By Weyl's inequality |lambda_2(L + dL) - lambda_2(L)| <= |dL|_2
<= 2 max_i sum_j |dw_ij|, and |dw/dt| <= max|w'| 2V = 6 V / R (max|w'| = 3 / R, at 3R/4), so
rho <= 12 Delta V / R for Delta the most falling links at one robot: a worst case far above
what teams do (the first-order fall, sum over the falling links of |w'| (v_i - v_j)^2 |d_ij'|,
is small for a large team, v ~ 1/sqrt(n)). The defaults come from that measurement
(benchmarks/mission_batch.py prints rho, the largest fall of lambda_2 per second under the
goal controller, per mission; docs/mission.md).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from agent.radio import link_weight, link_weight_slope

KINDS = ("goal", "connectivity")


@dataclass(frozen=True)
class ControlParams:
    """The controllers' constants (module docstring); defaults from benchmarks/mission_batch.py."""

    goal_gain: float = 1.0  # 1/s: u_goal = goal_gain (goal - p), saturated at the speed limit
    threshold: float = 0.5  # lambda*: the connectivity term is active when the estimate < it
    floor: float = 0.05  # eps < threshold: the bound lambda_2 must stay above
    conn_gain: float = 1.0  # k_c: the gain of the gradient term
    fall_rate: float = 1.0  # alpha (1/s): below lambda*, no link weight falls faster than it
    goal_tolerance: float = 0.05  # a robot is at its goal (or its target) within this distance

    def __post_init__(self) -> None:
        for name in ("goal_gain", "threshold", "conn_gain", "fall_rate", "goal_tolerance"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"control {name} must be a finite number > 0, not {value!r}")
        if not (math.isfinite(self.floor) and 0 <= self.floor < self.threshold):
            raise ValueError(
                f"control floor must be in [0, threshold {self.threshold:g}), not {self.floor!r}"
            )


@dataclass(frozen=True)
class Sense:
    """What one robot knows in a round: its own state, its estimate, its neighbours' messages."""

    position: np.ndarray  # mine [d]
    goal: np.ndarray  # [d]
    estimate: float | None  # my estimate of the weighted lambda_2 (0.0: disconnected; None: none)
    fiedler: float | None  # my unit-Fiedler-vector component
    #: linked neighbour -> (its position [d], its Fiedler component or None)
    neighbors: Mapping[str, tuple[np.ndarray, float | None]] = field(default_factory=dict)
    #: the centroid of the robots I know of but cannot reach, last known positions; None: none
    others: np.ndarray | None = None


def saturate(u: np.ndarray, speed_max: float) -> np.ndarray:
    """u scaled down to norm ``speed_max`` when it is longer."""
    norm = float(np.linalg.norm(u))
    return u * (speed_max / norm) if norm > speed_max else u


def integrate(p: np.ndarray, v: np.ndarray, dt: float) -> np.ndarray:
    """The single integrator over one step: p + dt v."""
    return np.asarray(p, dtype=np.float64) + dt * np.asarray(v, dtype=np.float64)


def heard(sense: Sense) -> tuple[np.ndarray, np.ndarray]:
    """My neighbours' positions [m, d] and Fiedler components [m] (nan: none heard)."""
    if not sense.neighbors:
        return np.zeros((0, len(sense.position))), np.zeros(0)
    q = np.array([np.asarray(x, dtype=np.float64) for x, _ in sense.neighbors.values()])
    f = np.array([np.nan if f is None else f for _, f in sense.neighbors.values()], float)
    return q, f


def lambda2_gradient(sense: Sense, radius: float) -> np.ndarray:
    """dlambda_2/dp_i = sum_j w'(d_ij) (v_i - v_j)^2 (p_i - p_j) / d_ij over my neighbours
    with a Fiedler component (module docstring); zeros without my own component."""
    return _gradient(sense, *heard(sense), radius)


def _gradient(sense: Sense, q: np.ndarray, f: np.ndarray, radius: float) -> np.ndarray:
    p = np.asarray(sense.position, dtype=np.float64)
    if sense.fiedler is None or len(q) == 0:
        return np.zeros_like(p)
    diff = p[None, :] - q
    d = np.linalg.norm(diff, axis=1)
    ok = (d > 0) & ~np.isnan(f)
    coef = link_weight_slope(d[ok], radius) * (sense.fiedler - f[ok]) ** 2 / d[ok]
    return (coef[:, None] * diff[ok]).sum(axis=0)


def connectivity_gain(estimate: float, params: ControlParams) -> float:
    """c(lambda): 0 at and above the threshold, k_c (1/sinh^2(lambda - eps) - 1/sinh^2(lambda*
    - eps)) between, inf at and below the floor (module docstring)."""
    if estimate >= params.threshold:
        return 0.0
    if estimate <= params.floor:
        return math.inf
    top = 1.0 / math.sinh(params.threshold - params.floor) ** 2
    return params.conn_gain * (1.0 / math.sinh(estimate - params.floor) ** 2 - top)


def goal_share(estimate: float, params: ControlParams) -> float:
    """s(lambda) = clip((lambda - eps) / (lambda* - eps), 0, 1): how much goal is left."""
    share = (estimate - params.floor) / (params.threshold - params.floor)
    return min(1.0, max(0.0, share))


class Controller:
    """One robot's controller: ``kind`` goal or connectivity (module docstring)."""

    def __init__(
        self, kind: str, radius: float, speed_max: float, params: ControlParams = ControlParams(),
        period: float | None = None,
    ) -> None:  # fmt: skip
        """``period``: the round's T (s), when known: no step then overshoots its target
        (the goal gain is at most 1 / T, and a target nearer than V T is reached in one
        round), which at k T >= 2 would leave a robot swinging about its goal for ever."""
        if period is not None and not (math.isfinite(period) and period > 0):
            raise ValueError(f"the period must be a finite number > 0 s, not {period!r}")
        if kind not in KINDS:
            raise ValueError(f"controller kind must be one of {KINDS}, not {kind!r}")
        if not (math.isfinite(radius) and radius > 0):
            raise ValueError(f"the range must be a finite number > 0, not {radius!r}")
        if not (math.isfinite(speed_max) and speed_max > 0):
            raise ValueError(f"the speed limit must be a finite number > 0, not {speed_max!r}")
        self.kind, self.radius, self.speed_max, self.params = kind, radius, speed_max, params
        self.period = period
        #: k, and at most 1 / T: the step T k (g - p) never passes the goal
        self.goal_gain = params.goal_gain if period is None else min(params.goal_gain, 1 / period)

    def goal_velocity(self, sense: Sense) -> np.ndarray:
        """u_goal = sat(k (g - p)) (k at most 1 / T when the period T is known)."""
        error = np.asarray(sense.goal, dtype=np.float64) - np.asarray(sense.position, float)
        return saturate(self.goal_gain * error, self.speed_max)

    def toward(self, position: np.ndarray, target: np.ndarray) -> np.ndarray:
        """Full speed toward ``target`` (no faster than reaches it in a round, when the
        period is known); zero within the tolerance of it."""
        gap = np.asarray(target, dtype=np.float64) - np.asarray(position, dtype=np.float64)
        norm = float(np.linalg.norm(gap))
        if norm <= self.params.goal_tolerance:
            return np.zeros_like(gap)
        speed = self.speed_max if self.period is None else min(self.speed_max, norm / self.period)
        return gap * (speed / norm)

    def velocity(self, sense: Sense) -> np.ndarray:
        """This round's velocity [d], norm <= ``speed_max``."""
        if self.kind == "goal":
            return self.goal_velocity(sense)
        position = np.asarray(sense.position, dtype=np.float64)
        if sense.estimate is None:
            return np.zeros_like(position)
        if sense.estimate <= 0.0:  # disconnected: reconnect
            if sense.others is None:
                return np.zeros_like(position)
            return self.toward(position, sense.others)
        q, f = heard(sense)
        gain = connectivity_gain(sense.estimate, self.params)
        grad = _gradient(sense, q, f, self.radius)
        if math.isinf(gain):  # at or below the floor: ascend alone, full speed
            norm = float(np.linalg.norm(grad))
            up = grad * (self.speed_max / norm) if norm > 0 else np.zeros_like(position)
            return self.guard(up, position, q, sense.estimate)
        u = goal_share(sense.estimate, self.params) * self.goal_velocity(sense) + gain * grad
        if sense.estimate < self.params.threshold:
            u = self.guard(u, position, q, sense.estimate)
        return saturate(u, self.speed_max)

    def guard(self, u: np.ndarray, p: np.ndarray, q: np.ndarray, estimate: float) -> np.ndarray:
        """u changed least (projections, then a scaling) so that it stretches no falling link
        faster than its share: e_ij' u <= a w / (2 |w'|) (module docstring, the link guard)."""
        if len(q) == 0:
            return u
        diff = p[None, :] - q
        d = np.linalg.norm(diff, axis=1)
        slope = link_weight_slope(d, self.radius)
        falling = (slope < 0) & (d > 0)
        if not falling.any():
            return u
        e = diff[falling] / d[falling, None]  # unit vectors away from each neighbour
        rate = self.params.fall_rate * goal_share(estimate, self.params)
        room = rate * link_weight(d[falling], self.radius) / (2.0 * -slope[falling])
        for _ in range(4):  # onto the most violated half-plane, a few times
            over = e @ u - room
            k = int(np.argmax(over))
            if over[k] <= 0:
                return u
            u = u - over[k] * e[k]
        out = e @ u
        bad = out > room
        return u * float(np.min(room[bad] / out[bad])) if bad.any() else u
