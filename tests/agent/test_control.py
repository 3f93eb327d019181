"""The controllers (agent/control.py) and the batch loop (agent/closed_loop.py): the lambda_2
gradient against a finite difference of the exact weighted lambda_2, the speed limit, the
goal law, reconnection, the link guard, and closed-loop runs of small missions."""

from __future__ import annotations

import numpy as np
import pytest

from agent.closed_loop import closed_loop, mission_metrics
from agent.control import (
    Controller,
    ControlParams,
    Sense,
    integrate,
    lambda2_gradient,
)
from agent.graphs import fiedler, geometric_links
from agent.mission import cluster
from agent.radio import link_lengths, link_weight, link_weight_slope

R, V = 1.0, 0.5
KINDS = ("goal", "connectivity")
#: 5 robots, several links in the fall zone (R/2 < d < R), one robot (4) on a single link
POS = np.array([[0.0, 0.0], [0.62, 0.1], [0.3, 0.7], [1.1, 0.55], [1.75, 0.6]])


def weights(pos: np.ndarray) -> np.ndarray:
    return np.where(geometric_links(pos, R), link_weight(link_lengths(pos), R), 0.0)


def sense_of(pos: np.ndarray, i: int, **kw: object) -> Sense:
    """Robot i's Sense with the exact lambda_2 and Fiedler vector of ``pos``."""
    lam, v = fiedler(weights(pos))
    links = geometric_links(pos, R)[i]
    nbrs = {str(j): (pos[j], float(v[j])) for j in np.flatnonzero(links)}
    base = dict(position=pos[i], goal=pos[i], estimate=lam, fiedler=float(v[i]), neighbors=nbrs)
    return Sense(**{**base, **kw})  # type: ignore[arg-type]


@pytest.mark.parametrize("i", [0, 1, 3, 4])
def test_the_gradient_is_the_derivative_of_the_weighted_lambda2(i: int) -> None:
    lam, _ = fiedler(weights(POS))
    assert lam > 0 and (link_weight_slope(link_lengths(POS), R) < 0).sum() >= 6
    h, fd = 1e-6, np.zeros(2)
    for a in range(2):
        up, down = POS.copy(), POS.copy()
        up[i, a] += h
        down[i, a] -= h
        fd[a] = (fiedler(weights(up))[0] - fiedler(weights(down))[0]) / (2 * h)
    grad = lambda2_gradient(sense_of(POS, i), R)
    assert np.linalg.norm(fd) > 1e-3  # the robot's links do move lambda_2
    assert np.allclose(grad, fd, rtol=1e-4, atol=1e-7)


def test_the_speed_limit_holds_for_every_kind_and_estimate() -> None:
    rng = np.random.default_rng(0)
    for _ in range(200):
        pos = POS + rng.normal(0, 0.05, POS.shape)
        i = int(rng.integers(len(pos)))
        goal = rng.normal(0, 10, 2)
        estimate = float(rng.choice([0.0, 0.01, 0.05, 0.2, 0.45, 3.0]))
        others = rng.normal(0, 5, 2)
        s = sense_of(pos, i, goal=goal, estimate=estimate, others=others)
        for kind in ("goal", "connectivity"):
            u = Controller(kind, R, V).velocity(s)
            assert np.linalg.norm(u) <= V + 1e-12


def test_the_goal_controller_goes_straight_and_slows_near_the_goal() -> None:
    ctrl = Controller("goal", R, V, ControlParams(goal_gain=2.0))
    s = Sense(position=np.array([1.0, 1.0]), goal=np.array([4.0, 5.0]), estimate=None,
              fiedler=None)  # fmt: skip
    assert np.allclose(ctrl.velocity(s), V * np.array([0.6, 0.8]))  # straight, full speed
    near = Sense(position=np.array([1.0, 1.0]), goal=np.array([1.1, 1.0]), estimate=0.0,
                 fiedler=None)  # fmt: skip
    assert np.allclose(ctrl.velocity(near), [0.2, 0.0])  # k (g - p) below the limit
    assert np.allclose(integrate(s.position, ctrl.velocity(s), 0.5), [1.15, 1.2])


def test_above_the_threshold_connectivity_is_the_goal_controller() -> None:
    s = sense_of(POS, 4, goal=np.array([5.0, 0.6]), estimate=10.0)
    conn, goal = Controller("connectivity", R, V), Controller("goal", R, V)
    assert np.allclose(conn.velocity(s), goal.velocity(s))


def test_reconnection_goes_to_the_others_at_full_speed() -> None:
    ctrl = Controller("connectivity", R, V)
    s = Sense(position=np.array([0.0, 0.0]), goal=np.array([-9.0, 0.0]), estimate=0.0,
              fiedler=0.3, others=np.array([3.0, 4.0]))  # fmt: skip
    assert np.allclose(ctrl.velocity(s), V * np.array([0.6, 0.8]))
    alone = Sense(position=np.zeros(2), goal=np.ones(2), estimate=0.0, fiedler=None)
    assert np.allclose(ctrl.velocity(alone), 0.0)  # nobody known: hold
    none_yet = Sense(position=np.zeros(2), goal=np.ones(2), estimate=None, fiedler=None)
    assert np.allclose(ctrl.velocity(none_yet), 0.0)  # no estimate yet: hold


def test_the_guard_bounds_the_stretch_of_each_falling_link() -> None:
    """Robot 4 (one link, to 3, at 0.65 R) pulled straight away from 3 by its goal."""
    params = ControlParams()
    ctrl = Controller("connectivity", R, V, params)
    d = float(np.linalg.norm(POS[4] - POS[3]))
    e = (POS[4] - POS[3]) / d
    for estimate in (0.45, 0.3, 0.2, params.floor):
        s = sense_of(POS, 4, goal=POS[4] + 10 * e, estimate=estimate)
        u = ctrl.velocity(s)
        share = min(1.0, max(0.0, (estimate - params.floor) / (params.threshold - params.floor)))
        room = params.fall_rate * share * link_weight(d, R) / (2 * -link_weight_slope(d, R))
        assert float(e @ u) <= room + 1e-12
        # a pull straight away from 3, alone, is cut to the room exactly
        held = ctrl.guard(V * e, POS[4], POS[3:4], estimate)
        assert float(e @ held) == pytest.approx(room) and room < V
    assert float(e @ u) <= 1e-12  # at the floor: not away from 3 at all
    assert float(e @ u) < 0  # and toward it: the ascent


def test_bad_arguments_are_one_line_errors() -> None:
    with pytest.raises(ValueError, match="kind must be one of"):
        Controller("swarm", R, V)
    with pytest.raises(ValueError, match="floor"):
        ControlParams(threshold=0.1, floor=0.2)
    with pytest.raises(ValueError, match="lag"):
        closed_loop(POS, POS, R, V, "goal", 3, lag=-1)


def spread(n: int = 6, seed: int = 3) -> tuple[np.ndarray, np.ndarray]:
    """A small spread: a connected cluster, goals far apart."""
    rng = np.random.default_rng(seed)
    starts = cluster(n, rng)
    return starts, rng.uniform(-6, 6, size=starts.shape)


def test_connectivity_keeps_a_small_spread_connected_where_goal_disconnects_it() -> None:
    """At the missions' speed (0.1 R/s) and with the flood's lag of a few rounds."""
    starts, goals = spread()
    runs = {c: closed_loop(starts, goals, 2.5, 0.25, c, 200, lag=3) for c in KINDS}
    assert (runs["goal"].lambda2 == 0).any()  # going straight breaks the team
    assert (runs["connectivity"].lambda2 > 0).all()
    m = mission_metrics(runs["connectivity"].positions, goals, 2.5, 0.2, 0.05)
    assert m.connected_fraction == 1.0 and m.goal_time is None


@pytest.mark.parametrize("spacing", [0.9, 0.95])  # just above the floor, and below it
def test_the_gradient_raises_a_low_lambda2(spacing: float) -> None:
    """A stretched line, every robot at its goal: only the gradient moves it (without the
    term nothing would), and lambda_2 climbs well over the floor."""
    starts = np.array([[spacing * k, 0.0] for k in range(4)])
    params = ControlParams()
    low = fiedler(weights(starts))[0]
    assert 0 < low < 2 * params.floor
    run = closed_loop(starts, starts, R, V, "connectivity", 40, lag=1)
    assert np.all(np.diff(run.weighted[:6]) > 0)
    assert run.weighted[10] > 3 * low and run.weighted.min() >= low


def test_after_a_cut_vertex_dies_the_survivors_reconnect() -> None:
    """A line 0-1-2-3-4 at 0.8 R, goals where they are: killing robot 2 cuts it in two, and
    the halves, going toward each other's last known centroid, link again."""
    starts = np.array([[0.8 * k, 0.0] for k in range(5)])
    run = closed_loop(starts, starts, R, 0.1, "connectivity", 150, lag=2, kill={2: 5})
    assert not run.alive[5:, 2].any() and np.allclose(run.positions[5:, 2], run.positions[5, 2])
    assert (run.lambda2[5:] == 0).any()  # cut by the kill
    back = np.flatnonzero(run.lambda2[5:] > 0)
    assert len(back) and (run.lambda2[5 + back[0] :] > 0).all()  # linked again, and stays


def test_drops_are_seeded_and_change_what_robots_hear() -> None:
    starts, goals = spread()
    a, b = (closed_loop(starts, goals, 2.5, 0.5, "connectivity", 60, drop=0.3, seed=1)
            for _ in range(2))  # fmt: skip
    c = closed_loop(starts, goals, 2.5, 0.5, "connectivity", 60, drop=0.0, seed=1)
    assert np.array_equal(a.positions, b.positions)
    assert not np.allclose(a.positions, c.positions)


def test_mission_metrics_on_a_hand_made_run() -> None:
    # two robots: 0 walks 3 steps of 0.1 to its goal, 1 stays at its goal; range 0.35
    p0 = np.array([[0.0, 0.0], [0.1, 0.0], [0.2, 0.0], [0.3, 0.0], [0.3, 0.0]])
    p1 = np.zeros((5, 2))
    pos = np.stack([p0, p1], axis=1)
    goals = np.array([[0.3, 0.0], [0.0, 0.0]])
    m = mission_metrics(pos, goals, 0.25, 0.5, 0.01)
    assert m.connected_fraction == pytest.approx(0.6)  # 0.3 is beyond the range
    assert m.longest_disconnected == 2 and m.min_lambda2 == 0.0
    assert m.robot_goal_times == (1.5, 0.0) and m.goal_time == 1.5
    assert m.path_lengths == pytest.approx((0.3, 0.0)) and m.max_path == pytest.approx(0.3)
    alive = np.ones((5, 2), bool)
    alive[2:, 1] = False  # robot 1 dies at round 2: the team is robot 0 alone from then on
    m = mission_metrics(pos, goals, 0.25, 0.5, 0.01, alive)
    assert m.reached_fraction == 1.0 and m.goal_time == 1.5


def test_a_long_round_does_not_swing_a_robot_about_its_goal() -> None:
    # k T = 2: without the period p(t+1) - g = -(p(t) - g), a swing for ever
    sense = Sense(np.array([0.0, 0.0]), np.array([0.1, 0.0]), 1.0, None)
    swing = Controller("goal", 1.0, 0.5, ControlParams(goal_gain=1.0))
    assert integrate(sense.position, swing.velocity(sense), 2.0) == pytest.approx([0.2, 0.0])
    ctrl = Controller("goal", 1.0, 0.5, ControlParams(goal_gain=1.0), period=2.0)
    assert integrate(sense.position, ctrl.velocity(sense), 2.0) == pytest.approx([0.1, 0.0])
    # the reconnection's full speed stops at its target too
    far = Controller("connectivity", 1.0, 0.5, period=2.0)
    split = Sense(np.zeros(2), np.array([5.0, 0.0]), 0.0, None, {}, np.array([0.3, 0.4]))
    assert integrate(split.position, far.velocity(split), 2.0) == pytest.approx([0.3, 0.4])
    with pytest.raises(ValueError, match="period"):
        Controller("goal", 1.0, 0.5, period=0.0)
