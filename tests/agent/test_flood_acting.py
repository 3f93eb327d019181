"""The flood of robots that act (agent/flood.py weighted mode, agent/flood_acting.py): exact
weighted lambda_2 and Fiedler vector on every robot, again after motion stops, 0 and the
others' centroid when the team splits, tombstones of killed robots left out."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse.csgraph

from agent import flood, flood_acting, graphs, radio

R = 0.25


def ids_of(n: int) -> list[str]:
    return [f"r{i:02d}" for i in range(n)]  # sorted as their indices: robot-id order


def weighted(pos: np.ndarray, radius: float = R) -> tuple[float, np.ndarray, np.ndarray]:
    """(lambda_2, Fiedler vector, adjacency) of the unit-disk team at ``pos``, weighted."""
    adj = graphs.geometric_links(pos, radius)
    w = np.where(adj, radio.link_weight(radio.link_lengths(pos), radius), 0.0)
    value, vector = graphs.fiedler(w)
    return value, vector, adj


def hop_diameter(adj: np.ndarray) -> int:
    d = scipy.sparse.csgraph.shortest_path(adj.astype(float), unweighted=True)
    return int(d.max())


def connected_team(n: int, seed: int, dim: int = 2, side: float = 0.6) -> np.ndarray:
    rng = np.random.default_rng(seed)
    while True:
        pos = rng.random((n, dim)) * side
        if graphs.lambda2(graphs.geometric_links(pos, R)) > 0:
            return pos


def exact_on_all(out: flood_acting.Round, value: float, vector: np.ndarray) -> bool:
    """Every live robot holds lambda_2 ``value`` and its own entry of ``vector`` (the live
    robots' Fiedler vector) to 1e-12."""
    live = out.live
    return bool(
        np.all(np.abs(out.estimate[live] - value) <= 1e-12)
        and np.all(np.abs(out.fiedler[live] - vector) <= 1e-12)
    )


def test_a_three_robot_line_weighs_its_links() -> None:
    # d = 0.3 under R = 0.4: x = (0.75 - 0.5) / 0.5 = 1/2, w = 1 - s(1/2) = 1/2; the path's
    # Laplacian is half the unweighted one: lambda_2 = 0.5 (unweighted: 1)
    pos = np.array([[0.0, 0.0], [0.3, 0.0], [0.6, 0.0]])
    out = flood_acting.run(["a", "b", "c"], 0.4, np.broadcast_to(pos, (5, 3, 2)))
    assert out[-1].estimate == pytest.approx([0.5] * 3, abs=1e-12)
    s = 1 / np.sqrt(2)
    assert out[-1].fiedler == pytest.approx([s, 0.0, -s], abs=1e-12)


@pytest.mark.parametrize("dim", [2, 3])
def test_a_team_standing_still_is_exact_on_every_robot_with_one_sign(dim: int) -> None:
    ids, pos = ids_of(15), connected_team(15, seed=dim, dim=dim)
    value, vector, adj = weighted(pos)
    unweighted = graphs.lambda2(adj)
    assert abs(value - unweighted) > 0.1  # a robot that ignored the weights would fail
    team = flood_acting.ActingFlood(ids, R)
    outs = [team.round(t, pos) for t in range(hop_diameter(adj) + 3)]
    assert exact_on_all(outs[-1], value, vector)
    dicts = [team.robots[r].fiedler for r in ids]
    assert all(d == dicts[0] for d in dicts)  # the same vector, the same sign, bit for bit
    assert dicts[0] == pytest.approx(dict(zip(ids, vector, strict=True)), abs=1e-12)
    assert all(team.robots[r].others_centroid() is None for r in ids)


def test_moving_robots_are_exact_again_d_rounds_after_their_last_move() -> None:
    n, stop, rounds = 20, 25, 45
    ids, start = ids_of(n), connected_team(n, seed=23, side=0.55)
    vel = np.random.default_rng(3).normal(size=(n, 2)) * 0.003
    path = np.array([start + vel * min(t, stop) for t in range(rounds)])
    value, vector, adj = weighted(path[-1])
    assert all(weighted(p)[0] > 0 for p in path)  # connected all along, its links changing
    assert sum(np.any(weighted(path[t])[2] != weighted(path[t - 1])[2]) for t in range(stop)) > 10
    team = flood_acting.ActingFlood(ids, R, count_bytes=True)
    outs = [team.round(t, path[t]) for t in range(rounds)]
    moving, still = outs[stop - 1].msg_bytes, outs[-1].msg_bytes
    assert still.min() > 0 and moving.min() > 2 * still.max()  # records with positions
    assert moving.max() < flood.BUDGET_BYTES
    seqs = [team.robots[r].seq for r in ids]
    assert min(seqs) >= stop  # every moving robot made its record anew every round
    d = hop_diameter(adj)
    assert all(exact_on_all(o, value, vector) for o in outs[stop + d :])
    assert not exact_on_all(outs[stop - 1], *weighted(path[stop - 1])[:2])  # lagging
    for r in ids:  # every robot holds every robot's record of where it stopped
        assert all(team.robots[r].db[o].pos == tuple(path[-1][k]) for k, o in enumerate(ids))


def two_groups(rounds: int, go: int, speed: float = 0.01) -> np.ndarray:
    """A line of 4 at x = 0 .. 0.3 and one at x = 0.5 .. 0.8 (a link across the gap of 0.2);
    the right group moves away along x from round ``go`` on (split once the gap is R)."""
    left = np.array([[0.1 * k, 0.0] for k in range(4)])
    right = left + [0.5, 0.0]
    return np.array(
        [np.vstack([left, right + [speed * max(0, t - go), 0.0]]) for t in range(rounds)]
    )


def test_a_split_team_estimates_0_and_knows_where_the_others_were() -> None:
    ids, path = ids_of(8), two_groups(40, go=8)
    outs = flood_acting.run(ids, R, path)
    assert outs[8].estimate == pytest.approx([weighted(path[8])[0]] * 8, abs=1e-12)
    last = outs[-1]
    assert np.all(last.estimate == 0.0)
    # the left group stood still: the right group holds its positions exactly
    for k in range(4, 8):
        assert last.centroid[k] == pytest.approx(path[0][:4].mean(0), abs=1e-12)
    # the left group: the right group's records of around the split (the gap reached R
    # after 5 rounds of motion); its robots moved on 22 rounds more
    split = 8 + 5
    for k in range(4):
        assert np.linalg.norm(last.centroid[k] - path[split][4:].mean(0)) <= 0.05
        assert np.linalg.norm(last.centroid[k] - path[-1][4:].mean(0)) > 0.2
    # each group holds its own weighted Fiedler vector
    value, vector, _ = weighted(path[-1][:4])
    assert value > 0 and last.fiedler[:4] == pytest.approx(vector, abs=1e-12)


def test_a_killed_robot_leaves_the_team_and_the_centroid() -> None:
    ids, path = ids_of(8), two_groups(50, go=8)
    # r07 (the right group's far end) is killed after the split: the left group buries it
    team = flood_acting.ActingFlood(ids, R, kills={7: 30})
    outs = [team.round(t, path[t]) for t in range(50)]
    assert not outs[-1].live[7] and np.isnan(outs[-1].estimate[7])
    for k in range(4):
        db = team.robots[ids[k]].db
        assert db["r07"].neighbors == frozenset()  # its tombstone
        held = np.mean([db[r].pos for r in ("r04", "r05", "r06")], axis=0)
        assert outs[-1].centroid[k] == pytest.approx(held, abs=1e-12)
        assert not np.allclose(outs[29].centroid[k], held)  # r07 counted before
    assert np.all(outs[-1].estimate[:7] == 0.0)  # still split
    # a connected team's kill: the survivors solve their own weighted graph, no one else left
    pos = np.array([[0.1 * k, 0.02 * (k % 2)] for k in range(6)])
    team = flood_acting.ActingFlood(ids_of(6), R, kills={5: 4})
    outs = [team.round(t, pos) for t in range(14)]
    value, vector, _ = weighted(pos[:5])
    assert exact_on_all(outs[-1], value, vector)
    for r in ids_of(5):
        assert team.robots[r].component == tuple(ids_of(5))
        assert team.robots[r].others_centroid() is None
        assert team.robots[r].db["r05"].neighbors == frozenset()


def test_dropped_messages_cost_rounds_and_a_dropped_sender_stays_a_neighbour() -> None:
    ids, pos = ids_of(12), connected_team(12, seed=4)
    value, vector, adj = weighted(pos)
    rng = np.random.default_rng(0)
    rounds = 60
    drops = rng.random((rounds, 12, 12)) < 0.2
    drops[rounds - 15 :] = False  # the faults stop
    j = int(np.nonzero(adj[0])[0][0])
    drops[3, 0, j] = True
    outs = flood_acting.run(ids, R, np.broadcast_to(pos, (rounds, 12, 2)), drops=drops)
    assert ids[j] in outs[3].neighbors[0]
    assert exact_on_all(outs[-1], value, vector)


def test_move_makes_a_new_record_only_when_the_position_changes() -> None:
    me = flood.LinkState("a", ["b"], radius=R, position=(0.0, 0.0))
    assert me.db["a"].pos == (0.0, 0.0) and me.seq == 0
    assert not me.move(np.array([0.0, 0.0])) and me.seq == 0
    assert me.move([0.1, 0.0]) and me.seq == 1
    rec = me.db["a"]
    assert rec.pos == (0.1, 0.0) and rec.neighbors == frozenset({"b"}) and me.log[-1] is rec
    static = flood.LinkState("a", ["b"])
    assert static.db["a"].pos is None and static.fiedler == {}


def test_a_link_at_the_range_weighs_0_and_one_without_positions_weighs_1() -> None:
    a = flood.LinkState("a", ["b"], radius=0.5, position=(0.0, 0.0))
    b = flood.LinkState("b", ["a"], radius=0.5, position=(0.5, 0.0))  # at R: w = 0
    for t in range(3):
        ma, mb = a.message("r", t), b.message("r", t)
        a.step(t, {"b": mb})
        b.step(t, {"a": ma})
    assert a.closed and a.component == ("a", "b") and a.estimate == 0.0
    assert set(a.fiedler) == {"a", "b"}
    links = [("a", "b"), ("b", "c")]
    w = flood.link_weights(["a", "b", "c"], links, [(0.0, 0.0), None, (0.1, 0.0)], 0.5)
    assert w.tolist() == [[0, 1, 0], [1, 0, 1], [0, 1, 0]]
    w = flood.link_weights(["a", "b"], [("a", "b")], [(0.0, 0.0), (0.3, 0.4)], 1.0)
    assert w[0, 1] == w[1, 0] == pytest.approx(float(radio.link_weight(0.5, 1.0)))
