"""The flood estimator (agent/flood.py): exact on every family, at the round the hop
eccentricity says, through kills, partitions and drops; its messages stay within budget."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from agent import flood, formations, wire
from agent.simulate import Heard


def exact(adj: np.ndarray) -> float:
    a = np.asarray(adj, dtype=np.float64)
    return float(np.sort(scipy.linalg.eigvalsh(np.diag(a.sum(1)) - a))[1])


def eccentricities(adj: np.ndarray) -> np.ndarray:
    d = scipy.sparse.csgraph.shortest_path(np.asarray(adj, dtype=np.float64), unweighted=True)
    return d.max(axis=1).astype(int)


def ids_of(adj: np.ndarray) -> list[str]:
    return [f"r{i}" for i in range(len(adj))]


@pytest.mark.parametrize("family", formations.FAMILIES)
def test_every_robot_is_exact_after_its_eccentricity_and_stops_two_rounds_later(
    family: str,
) -> None:
    rng = np.random.default_rng([5, formations.FAMILIES.index(family)])
    for n in (6, 23):
        adj, _ = formations.draw(family, n, rng)
        ids = ids_of(adj)
        out = flood.simulate(ids, adj, 200)
        want, ecc = exact(adj), eccentricities(adj)
        for k, rid in enumerate(ids):
            o = out[rid]
            assert o.closed and o.estimate == pytest.approx(want, abs=1e-9), (family, n, rid)
            assert o.exact_round == ecc[k] - 1 and o.rounds == ecc[k] + 2, (family, n, rid)
            assert o.component == tuple(sorted(ids))


def test_before_closure_the_estimate_is_the_known_part_and_not_a_bound() -> None:
    adj, _ = formations.draw("line", 9, np.random.default_rng(0))
    adj = np.zeros((9, 9), dtype=bool)
    for i in range(8):
        adj[i, i + 1] = adj[i + 1, i] = True
    out = flood.simulate(ids_of(adj), adj, 50)
    first = out["r0"].estimates[0]  # round 0: r0 and r1 confirmed, a 2-robot team
    assert first == pytest.approx(2.0)
    assert first > exact(adj)  # above the team's value: not a lower bound
    assert out["r4"].estimates[0] == pytest.approx(1.0)  # the 3-robot line around r4


def test_after_a_kill_the_survivors_solve_their_own_groups() -> None:
    adj, _ = formations.draw("lattice", 20, np.random.default_rng(3))
    ids = ids_of(adj)
    # kill a robot whose loss splits the team if there is one, else the first robot
    victim = 0
    for k in range(len(ids)):
        keep = [j for j in range(len(ids)) if j != k]
        if not formations.connected(adj[np.ix_(keep, keep)]):
            victim = k
            break
    killed = {ids[victim]: 2}
    out = flood.simulate(ids, adj, 200, heard=Heard(tuple(ids), adj, killed=killed), killed=killed)
    assert ids[victim] not in out
    keep = [j for j in range(len(ids)) if j != victim]
    sub = adj[np.ix_(keep, keep)]
    for comp in _components(sub):
        members = [keep[j] for j in comp]
        want = exact(adj[np.ix_(members, members)]) if len(members) > 1 else 0.0
        for j in members:
            o = out[ids[j]]
            assert o.closed and o.estimate == pytest.approx(want, abs=1e-9)
            assert set(o.component) == {ids[m] for m in members}


def _components(adj: np.ndarray) -> list[list[int]]:
    count, labels = scipy.sparse.csgraph.connected_components(adj.astype(float), directed=False)
    return [list(np.nonzero(labels == c)[0]) for c in range(count)]


def test_a_partition_gives_each_group_its_own_lambda2() -> None:
    adj, _ = formations.draw("platoon", 12, np.random.default_rng(1))
    ids = ids_of(adj)
    left = {ids[i] for i in range(len(ids)) if i % 6 < 3}  # columns 0-2 of the 2 x 6 ladder
    cut = {
        (a, b): 1.0
        for i, a in enumerate(ids)
        for j, b in enumerate(ids)
        if adj[i, j] and (a in left) != (b in left)
    }
    heard = Heard(tuple(ids), adj, drop_pairs=cut)
    out = flood.simulate(ids, adj, 200, heard=heard)
    for group in (left, set(ids) - left):
        members = [i for i, r in enumerate(ids) if r in group]
        want = exact(adj[np.ix_(members, members)])
        for r in group:
            assert out[r].closed and out[r].estimate == pytest.approx(want, abs=1e-9)


@pytest.mark.parametrize("seed", range(4))
def test_dropped_messages_cost_rounds_never_a_record(seed: int) -> None:
    adj, _ = formations.draw("rgg-square", 25, np.random.default_rng(seed))
    ids = ids_of(adj)
    out = flood.simulate(ids, adj, 300, heard=Heard(tuple(ids), adj, seed=seed, drop_p=0.2))
    want = exact(adj)
    assert all(o.closed and abs(o.estimate - want) <= 1e-9 for o in out.values())  # type: ignore[operator]


def test_counted_bytes_are_each_robots_total_and_its_largest_message() -> None:
    adj, _ = formations.draw("rgg-square", 12, np.random.default_rng(1))
    ids = ids_of(adj)
    out = flood.simulate(ids, adj, 200, count_bytes=True)
    for k, rid in enumerate(ids):
        o = out[rid]
        nbrs = [ids[int(j)] for j in np.nonzero(adj[k])[0]]
        first = len(wire.encode(flood.LinkState(rid, nbrs).message("sim", 0, final=False)))
        assert o.rounds > 1 and first <= o.msg_bytes_max < o.sent_bytes, rid
        assert o.sent_bytes <= o.msg_bytes_max * (o.rounds + 1), rid  # one message a round
    quiet = flood.simulate(ids, adj, 200)
    assert all(o.sent_bytes == o.msg_bytes_max == 0 for o in quiet.values())


def test_a_lost_message_is_sent_again_from_the_neighbours_ack() -> None:
    a = flood.LinkState("a", ["b"])
    b = flood.LinkState("b", ["a"])
    m0 = a.message("r", 0)
    assert [r.origin for r in m0.records] == ["a"] and (m0.start, m0.end) == (0, 1)
    b.step(0, {}, ())  # a's round-0 message is lost
    a.step(0, {"b": b.message("r", 0)}, ())
    a.step(1, {"b": b.message("r", 1)}, ())  # b still acks 0 of a's log: go back
    assert a.rewinds == 1 and a.cursor == 0
    again = a.message("r", 2)
    # from a's log position 0: its own record and b's, which it learnt since
    assert [r.origin for r in again.records] == ["a", "b"] and again.start == 0


def test_a_message_holds_at_most_the_budget_and_the_rest_follows() -> None:
    me = flood.LinkState("hub", [f"n{i}" for i in range(999)])  # the most a team allows
    for i in range(3000):  # 3,000 records learnt in one round
        me._accept(wire.Record(f"n{i}", 0, frozenset({"hub", f"x{i}", f"y{i}"})))
    seen: set[str] = set()
    for t in range(10):
        msg = me.message("run1", t)
        data = wire.encode(msg)
        assert len(data) <= flood.BUDGET_BYTES + 1024 < wire.MAX_MESSAGE_BYTES
        seen |= {r.origin for r in msg.records}
    assert len(seen) == 3001 and me.cursor == len(me.log)


def test_the_flood_message_round_trips_and_bad_ones_are_refused() -> None:
    rec = wire.Record("a", 3, frozenset({"b", "c"}))
    msg = wire.Flood("run1", "a", 4, (rec,), 2, 5, {"b": 1, "c": 0}, final=True)
    back = wire.decode(wire.encode(msg), run="run1")
    assert isinstance(back, wire.Flood)
    assert back.records == (rec,) and (back.start, back.end, back.round) == (2, 5, 4)
    assert dict(back.acks) == {"b": 1, "c": 0} and back.final
    body = {
        "v": wire.WIRE_VERSION, "type": "flood", "run": "run1", "from": "a", "round": 0,
        "records": [["a", 0, ["b"]]], "start": 0, "end": 1, "acks": [], "final": False,
    }  # fmt: skip
    import msgpack

    for change, reason in [
        ({"records": [["a", 0, ["a"]]]}, "malformed"),  # lists itself
        ({"records": [["a", 0, ["b", "b"]]]}, "malformed"),
        ({"records": [["a", -1, ["b"]]]}, "malformed"),
        ({"records": [["a\n", 0, ["b"]]]}, "malformed"),
        ({"start": 2, "end": 1}, "malformed"),
        ({"acks": [["b", 1], ["b", 2]]}, "malformed"),
        ({"acks": [["b", True]]}, "malformed"),
        ({"final": 1}, "malformed"),
        ({"v": wire.WIRE_VERSION - 1}, "version"),
    ]:
        bad = msgpack.packb({**body, **change}, use_bin_type=True)
        with pytest.raises(wire.WireError) as err:
            wire.decode(bad, run="run1")
        assert err.value.reason == reason, change


def test_an_inbox_takes_flood_messages_only_in_a_flood_run() -> None:
    flood_msg = wire.encode(wire.Flood("run1", "b", 0, (), 0, 0, {}))
    state = wire.encode(wire.State("run1", "b", 0, np.zeros(4)))
    key = "gnnl2/run1/state/b"
    for is_flood, good, bad in [(True, flood_msg, state), (False, state, flood_msg)]:
        box = wire.Inbox(run="run1", neighbors=frozenset({"b"}), hidden_size=4, steps=3,
                         flood=is_flood)  # fmt: skip
        assert box.offer(key, bad) is None and box.dropped["malformed"] == 1
        assert box.offer(key, good) is not None and "b" in box.states(0)
