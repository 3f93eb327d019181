"""Motion models (agent/motion.py), trajectory files (agent/trajectory.py), the loss curve
(agent/radio.py) and the graph per round (agent/world.py), checked against brute force."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from agent.motion import Arena, MotionError, WaypointPath, rigid_paths, waypoint_paths
from agent.radio import LossCurve
from agent.trajectory import parse_trajectory, read_trajectory
from agent.world import MotionOptions, graphs_of, timeline

ARENA = Arena((0.0, 0.0), (2.0, 1.0))


def test_waypoint_stays_in_the_arena_moves_at_its_speed_and_pauses() -> None:
    path = WaypointPath("7", np.array([0.5, 0.5]), ARENA, speed=0.3, pause_s=2.0, seed=4)
    dt = 0.01
    ts = np.arange(0.0, 60.0, dt)
    pos = np.stack([path.at(t) for t in ts])
    assert all(ARENA.contains(p) for p in pos)
    steps = np.linalg.norm(np.diff(pos, axis=0), axis=1)
    assert steps.max() <= 0.3 * dt + 1e-12  # never faster than its speed
    assert len(path.arrives) >= 5  # it went to several waypoints in a minute
    for k, arrive in enumerate(path.arrives[:-1]):
        here = path.waypoint(k)
        # it waits pause_s at each waypoint, then leaves at its speed (not slower)
        for t in (arrive, arrive + 1.0, arrive + 2.0):
            assert np.allclose(path.at(t), here, atol=1e-12)
        assert path.departs[k + 1] == pytest.approx(arrive + 2.0)
        moved = np.linalg.norm(path.at(arrive + 2.0 + 0.1) - here)
        leg = np.linalg.norm(path.waypoint(k + 1) - here)
        assert moved == pytest.approx(min(0.03, leg))
    assert np.allclose(path.at(0.0), [0.5, 0.5])


def test_waypoints_are_uniform_in_the_arena_and_3d_works() -> None:
    path = WaypointPath("0", np.array([1.0, 0.5]), ARENA, 1.0, 0.0, seed=0)
    points = np.stack([path.waypoint(k) for k in range(2000)])
    assert all(ARENA.contains(p) for p in points)
    assert np.allclose(points.mean(axis=0), [1.0, 0.5], atol=0.05)
    assert np.allclose(points.min(axis=0), [0, 0], atol=0.01)
    assert np.allclose(points.max(axis=0), [2, 1], atol=0.01)
    box = Arena.of([0, 0, 0, 1, 1, 1])
    p3 = WaypointPath("0", np.array([0.5, 0.5, 0.5]), box, 0.2, 0.5, seed=1)
    assert all(box.contains(p3.at(t)) for t in np.arange(0, 30, 0.5))


def test_a_waypoint_path_is_seeded_per_robot_and_order_free() -> None:
    starts = np.array([[0.2, 0.2], [1.0, 0.5], [1.8, 0.8]])
    a = waypoint_paths(["a", "b", "c"], starts, ARENA, 0.2, 1.0, seed=5)
    b = waypoint_paths(["a", "b", "c"], starts, ARENA, 0.2, 1.0, seed=5)
    late_first = [p.at(40.0) for p in b]  # evaluated out of order, the same positions
    for t in (0.0, 3.3, 17.0, 40.0):
        assert all(np.array_equal(p.at(t), q.at(t)) for p, q in zip(a, b, strict=True))
    assert all(np.array_equal(p.at(40.0), q) for p, q in zip(a, late_first, strict=True))
    other = waypoint_paths(["a", "b", "c"], starts, ARENA, 0.2, 1.0, seed=6)
    assert not np.array_equal(a[0].at(20.0), other[0].at(20.0))
    # a robot's path is its own: the same in a team without the others
    alone = waypoint_paths(["b"], starts[1:2], ARENA, 0.2, 1.0, seed=5)[0]
    assert np.array_equal(alone.at(33.0), a[1].at(33.0))


def test_waypoint_input_errors_are_one_line() -> None:
    with pytest.raises(MotionError, match="outside the arena"):
        WaypointPath("x", np.array([3.0, 0.0]), ARENA, 1.0, 0.0, 0)
    with pytest.raises(MotionError, match="--speed must be"):
        WaypointPath("x", np.array([1.0, 0.5]), ARENA, 0.0, 0.0, 0)
    with pytest.raises(MotionError, match="bounding box is flat"):
        waypoint_paths(["a", "b"], np.array([[0.0, 0.0], [1.0, 0.0]]), None, 1.0, 0.0, 0)
    with pytest.raises(MotionError, match="finite low corner below"):
        Arena.of([0, 0, 0, 1])
    with pytest.raises(MotionError, match=">= 0"):
        WaypointPath("x", np.array([1.0, 0.5]), ARENA, 1.0, 0.0, 0).at(-1.0)


@pytest.mark.parametrize("dim", [2, 3])
def test_rigid_motion_keeps_every_distance_and_moves_the_centroid(dim: int) -> None:
    starts = np.random.default_rng(2).uniform(0, 1, size=(7, dim))
    velocity = (0.1, -0.2, 0.05)[:dim]
    paths = rigid_paths(starts, velocity, turn_rate=0.3)
    c0 = starts.mean(axis=0)
    d0 = np.linalg.norm(starts[:, None] - starts[None], axis=-1)
    for t in (0.0, 0.7, 5.0, 31.0):
        pos = np.stack([p.at(t) for p in paths])
        assert np.allclose(np.linalg.norm(pos[:, None] - pos[None], axis=-1), d0)
        assert np.allclose(pos.mean(axis=0), c0 + np.array(velocity) * t)
        before, after = starts[0] - c0, pos[0] - pos.mean(axis=0)
        turned = math.atan2(after[1], after[0]) - math.atan2(before[1], before[0])
        assert math.remainder(turned - 0.3 * t, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)
    assert np.allclose(rigid_paths(starts, (0.0, 0.0), 0.0)[3].at(9.0), starts[3])
    with pytest.raises(MotionError, match="components"):
        rigid_paths(starts, (1.0,), 0.0)


TRAJ = """t,robot,x,y
0,a,0,0
0,b,1,1
2,a,2,0
# a comment, then a blank line

4, a, 2, 4
1,b,1,3
"""


def test_a_trajectory_is_exact_at_its_times_and_linear_between() -> None:
    a, b = parse_trajectory(TRAJ, ["a", "b"], "t.csv")
    for t, want in ((0, [0, 0]), (2, [2, 0]), (4, [2, 4])):
        assert np.array_equal(a.at(t), want)
    assert np.allclose(a.at(1.0), [1, 0]) and np.allclose(a.at(3.5), [2, 3])
    assert np.allclose(a.at(0.5), [0.5, 0])
    assert np.allclose(b.at(0.25), [1, 1.5])
    assert np.array_equal(a.at(10.0), [2, 4]) and np.array_equal(b.at(7.0), [1, 3])
    late = parse_trajectory("t,robot,x,y,z\n3,a,1,2,3\n5,a,1,2,5\n", ["a"], "z.csv")[0]
    assert np.array_equal(late.at(0.0), [1, 2, 3]) and np.allclose(late.at(4.0), [1, 2, 4])


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("t,robot,x,y\n0,a,0,0\n0,c,1,1\n", "line 3: robot 'c' is not in the team"),
        ("t,robot,x,y\n2,a,0,0\n1,b,0,0\n1,a,1,1\n", "line 4: robot a's time 1 does not inc"),
        ("t,robot,x,y\n0,a,0,0\n", "robot 'b' has no row"),
        ("time,id,x,y\n0,a,0,0\n", "line 1: the header must be"),
        ("t,robot,x,y\n0,a,0\n", "line 2: 3 values, the header has 4"),
        ("t,robot,x,y\n0,a,0,zz\n", "line 2: 'zz' is not a number"),
        ("t,robot,x,y\n-1,a,0,0\n", "line 2: time -1 is negative"),
        ("t,robot,x,y\n0,a,nan,0\n", "not a finite number"),
        ("", "empty trajectory"),
    ],
)
def test_a_malformed_trajectory_is_one_line_naming_the_file(text: str, problem: str) -> None:
    with pytest.raises(MotionError, match=problem) as err:
        parse_trajectory(text, ["a", "b"], "bad.csv")
    assert str(err.value).startswith("bad.csv") and "\n" not in str(err.value)


def test_read_trajectory_refuses_a_directory(tmp_path: Path) -> None:
    with pytest.raises(MotionError, match="cannot read the trajectory"):
        read_trajectory(tmp_path, ["a"])


def test_the_loss_curve_is_the_documented_smoothstep() -> None:
    curve = LossCurve(start=0.5, max=0.8)
    r = 2.0
    assert curve.drop(0.0, r) == 0.0 and curve.drop(1.0, r) == 0.0  # up to start x range
    assert curve.drop(1.5, r) == pytest.approx(0.4)  # halfway: s(1/2) = 1/2
    assert curve.drop(1.25, r) == pytest.approx(0.8 * (3 / 16 - 2 / 64))  # s(1/4)
    assert curve.drop(2.0 - 1e-9, r) == pytest.approx(0.8)
    assert curve.drop(2.0, r) == 1.0 and curve.drop(5.0, r) == 1.0  # no link
    d = np.linspace(0, 1.999, 500)
    p = curve.drop(d, r)
    assert np.all(np.diff(p) >= 0)  # more loss farther away
    h = 1e-5  # zero slope where the loss begins and at the range
    assert abs(curve.drop(1.0 + h, r) - curve.drop(1.0, r)) / h < 1e-3
    assert abs(curve.drop(2.0 - h, r) - curve.drop(2.0 - 2 * h, r)) / h < 1e-3
    assert LossCurve.from_dict({"model": "smoothstep"}) == LossCurve()
    assert LossCurve.from_dict(curve.to_dict()) == curve


@pytest.mark.parametrize(
    ("data", "problem"),
    [
        ({"model": "linear"}, "loss model 'linear' is not known"),
        ({"model": "smoothstep", "start": 1}, "'start' must be a number in \\[0, 1\\)"),
        ({"model": "smoothstep", "max": 0}, "'max' must be a number in \\(0, 1\\]"),
        ({"model": "smoothstep", "max": True}, "'max' must be"),
        ({"model": "smoothstep", "p": 1}, "unknown key"),
        ({"start": 0.2}, "needs a 'model'"),
        ([1], "must be an object"),
    ],
)
def test_a_bad_loss_curve_is_one_line(data: object, problem: str) -> None:
    with pytest.raises(ValueError, match=problem):
        LossCurve.from_dict(data)


def brute_force(paths: list, ids: list[str], radius: float, period: float, rounds: int):
    """Links, gains, losses and lambda_2 per round, the slow way (loops, scipy)."""
    out = []
    before: set[frozenset[str]] = set()
    for r in range(rounds):
        pos = [p.at(r * period) for p in paths]
        links = {
            frozenset((ids[i], ids[j]))
            for i, j in itertools.combinations(range(len(ids)), 2)
            if math.dist(pos[i], pos[j]) < radius
        }
        lap = np.zeros((len(ids), len(ids)))
        for link in links:
            i, j = (ids.index(x) for x in link)
            lap[i, j] = lap[j, i] = -1
        lap -= np.diag(lap.sum(axis=1))
        lam = scipy.linalg.eigh(lap, eigvals_only=True)[1]
        gained, lost = (links - before, before - links) if r else (set(), set())
        out.append((links, gained, lost, lam if lam > 1e-9 else 0.0))
        before = links
    return out


def test_the_links_per_round_and_their_changes_match_brute_force() -> None:
    ids = [f"r{k}" for k in range(12)]
    starts = np.random.default_rng(8).uniform(0, 1, size=(12, 2))
    options = MotionOptions(motion="waypoint", speed=0.08, pause_s=0.5)
    tl = timeline(options.paths(ids, starts, seed=3), ids, 0.35, 0.5, 80)
    want = brute_force(options.paths(ids, starts, seed=3), ids, 0.35, 0.5, 80)
    assert tl.changes > 20 and 0 < tl.disconnected < 80  # links came and went
    for r, (links, gained, lost, lam) in enumerate(want):
        assert {frozenset(lk) for lk in tl.links[r]} == links
        assert {frozenset(lk) for lk in tl.gained[r]} == gained
        assert {frozenset(lk) for lk in tl.lost[r]} == lost
        assert tl.lambda2[r] == pytest.approx(lam, abs=1e-9)
        order = [(ids.index(a), ids.index(b)) for a, b in tl.links[r]]
        assert all(i < j for i, j in order) and order == sorted(order)  # robot order
    assert tl.changes == sum(len(g) + len(lo) for _, g, lo, _ in want)
    assert tl.disconnected == sum(1 for *_, lam in want if lam == 0.0)


def test_a_hand_made_motion_gains_and_loses_the_links_it_should() -> None:
    # b walks from a to c: a-b, then a-b-c (a path: lambda_2 = 1), then b-c alone
    pos = np.array([[[0, 0], [0.5, 0], [2, 0]], [[0, 0], [1, 0], [2, 0]],
                    [[0, 0], [1.5, 0], [2, 0]]], dtype=float)  # fmt: skip
    tl = graphs_of(["a", "b", "c"], pos, 1.1, 2.0, LossCurve(start=0.0))
    assert tl.links == ((("a", "b"),), (("a", "b"), ("b", "c")), (("b", "c"),))
    assert tl.gained == ((), (("b", "c"),), ()) and tl.lost == ((), (), (("a", "b"),))
    assert tl.lambda2.tolist() == [0.0, pytest.approx(1.0), 0.0] and tl.disconnected == 2
    assert tl.changes == 2 and tl.time(2) == 4.0
    assert tl.drop is not None and tl.drop[0] == pytest.approx(LossCurve(start=0.0).drop(0.5, 1.1))


def test_the_same_seed_gives_the_same_timeline() -> None:
    ids = [str(k) for k in range(8)]
    starts = np.random.default_rng(1).uniform(0, 1, size=(8, 2))
    options = MotionOptions(motion="waypoint", speed=0.1, pause_s=1.0)

    def run(seed: int):
        return timeline(options.paths(ids, starts, seed), ids, 0.4, 0.25, 60, LossCurve())

    a, b, c = run(1), run(1), run(2)
    assert a.links == b.links and np.array_equal(a.lambda2, b.lambda2)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.drop, b.drop)
    assert a.links != c.links
    assert a.drop is not None and np.all((a.drop >= 0) & (a.drop <= 1))


def test_motion_options_refuse_flags_of_another_model() -> None:
    MotionOptions(motion="rigid", velocity=(1.0, 0.0)).validate(["motion", "velocity"])
    with pytest.raises(MotionError, match="--speed is for --motion waypoint"):
        MotionOptions(motion="rigid").validate(["motion", "speed"])
    with pytest.raises(MotionError, match="--turn-rate needs a --motion"):
        MotionOptions().validate(["turn_rate"])
    with pytest.raises(MotionError, match="needs --trajectory FILE"):
        MotionOptions(motion="trajectory").validate(["motion"])
    with pytest.raises(ValueError, match="--pause-s must be"):
        MotionOptions(motion="waypoint", pause_s=-1.0).validate()
    with pytest.raises(MotionError, match="--speed must be"):
        MotionOptions(motion="waypoint", speed=math.inf).validate()
