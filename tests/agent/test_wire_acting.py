"""The wire's fields of robots that act (agent/wire.py): pos and fiedler, and a record's pos."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest

from agent import wire


def _body(msg: wire.Message) -> dict:
    return msgpack.unpackb(wire.encode(msg), raw=False)


def test_a_state_and_a_flood_carry_position_and_fiedler_as_their_last_keys() -> None:
    s = wire.State("run1", "a", 3, np.ones(4), None, (0.5, 0.25), -0.3)
    assert list(_body(s))[-2:] == ["pos", "fiedler"]
    back = wire.decode(wire.encode(s), run="run1")
    assert isinstance(back, wire.State) and back.pos == (0.5, 0.25) and back.fiedler == -0.3
    rec = wire.Record("a", 1, frozenset({"b"}), (1.0, 2.0))
    f = wire.Flood("run1", "a", 2, (rec, wire.Record("b", 0, frozenset({"a"}))), 0, 2, {"b": 1},
                   False, (1.0, 2.0, 0.5), None)  # fmt: skip
    got = wire.decode(wire.encode(f), run="run1")
    assert isinstance(got, wire.Flood)
    assert got.pos == (1.0, 2.0, 0.5) and got.fiedler is None
    assert got.records[0].pos == (1.0, 2.0) and got.records[1].pos is None
    assert "pos" not in _body(wire.State("run1", "a", 3, np.ones(4)))


def _raw(body: dict) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def _state(**extra: object) -> dict:
    body = {"v": 3, "type": "state", "run": "run1", "from": "a", "round": 0,
            "h": np.ones(2).tobytes()}  # fmt: skip
    body.update(extra)
    return body


@pytest.mark.parametrize(
    ("extra", "reason"),
    [
        ({"pos": [1.0], "fiedler": None}, "malformed"),
        ({"pos": [1.0, "x"], "fiedler": None}, "malformed"),
        ({"pos": [1.0, float("nan")], "fiedler": None}, "nonfinite"),
        ({"pos": [1.0, 2.0], "fiedler": "x"}, "malformed"),
        ({"pos": [1.0, 2.0], "fiedler": float("inf")}, "nonfinite"),
        ({"pos": [1.0, 2.0]}, "malformed"),  # both keys or neither
        ({"fiedler": 0.1, "pos": [1.0, 2.0]}, "malformed"),  # in their order
    ],
)
def test_a_bad_position_or_fiedler_is_dropped_with_its_reason(extra: dict, reason: str) -> None:
    with pytest.raises(wire.WireError) as exc:
        wire.decode(_raw(_state(**extra)), run="run1")
    assert exc.value.reason == reason


def test_a_record_with_a_bad_position_is_malformed_and_an_encoder_refuses_bad_input() -> None:
    body = {"v": 3, "type": "flood", "run": "run1", "from": "a", "round": 0,
            "records": [["a", 0, [], [1.0]]], "start": 0, "end": 1, "acks": [],
            "final": False}  # fmt: skip
    with pytest.raises(wire.WireError, match="position"):
        wire.decode(_raw(body), run="run1")
    with pytest.raises(wire.WireError, match="without a position"):
        wire.encode(wire.State("run1", "a", 0, np.ones(2), None, None, 0.5))
    with pytest.raises(wire.WireError, match="2 or 3 finite"):
        wire.encode(wire.State("run1", "a", 0, np.ones(2), None, (1.0, float("nan"))))


def test_the_inbox_keeps_each_senders_position_and_fiedler_by_round() -> None:
    inbox = wire.Inbox(run="run1", neighbors=frozenset({"b"}), hidden_size=2, steps=4)
    msg = wire.State("run1", "b", 1, np.ones(2), None, (0.1, 0.2), 0.7)
    from agent import keys

    assert inbox.offer(keys.state("run1", "b"), wire.encode(msg)) is not None
    assert inbox.acts(1) == {"b": ((0.1, 0.2), 0.7)} and inbox.acts(0) == {}
    inbox.advance(2)
    assert inbox.acts(1) == {}


def _flood_raw(sender: str, round_: int, pos: list[float], records: list) -> bytes:
    body = {"v": 3, "type": "flood", "run": "run1", "from": sender, "round": round_,
            "records": records, "start": 0, "end": len(records), "acks": [],
            "final": False, "pos": pos, "fiedler": None}  # fmt: skip
    return _raw(body)


def test_a_robot_out_of_reach_is_read_for_its_position_only() -> None:
    from agent import keys

    inbox = wire.Inbox(run="run1", neighbors=frozenset({"b", "c"}), hidden_size=2, steps=6,
                       flood=True)  # fmt: skip
    inbox.far = lambda sender, t: sender == "c" and t <= 1  # c cannot be in range then
    bad_records = [["c", 0, ["c"]]]  # lists itself: malformed, were it read
    key_c, key_b = keys.state("run1", "c"), keys.state("run1", "b")
    assert inbox.offer(key_c, _flood_raw("c", 0, [3.0, 0.0], bad_records)) is None
    assert inbox.acts(0) == {"c": ((3.0, 0.0), None)}  # its position, kept for its round
    assert inbox.states(0) == {} and inbox.far_count == 1 and not inbox.dropped
    # in reach: read whole, and its bad record drops it
    assert inbox.offer(key_b, _flood_raw("b", 0, [0.5, 0.0], bad_records)) is None
    assert inbox.dropped["malformed"] == 1 and "b" not in inbox.acts(0)
    assert inbox.offer(key_b, _flood_raw("b", 0, [0.5, 0.0], [["b", 0, []]])) is not None
    assert set(inbox.states(0)) == {"b"}
    # a bad position is read, far or not: dropped with its reason
    assert inbox.offer(key_c, _flood_raw("c", 1, [float("nan"), 0.0], [])) is None
    assert inbox.dropped["nonfinite"] == 1 and inbox.far_count == 1
    # a round where c may be in range (or not yet known): read whole
    assert inbox.offer(key_c, _flood_raw("c", 2, [2.0, 0.0], [["c", 1, []]])) is not None
    assert set(inbox.states(2)) == {"c"}
    # a far message of a round already past counts, and keeps nothing
    inbox.advance(2)
    assert inbox.offer(key_c, _flood_raw("c", 1, [3.0, 0.0], [])) is None
    assert inbox.far_count == 2 and inbox.acts(1) == {} and not inbox.dropped["stale"]


def test_a_relayed_record_decodes_to_what_the_checks_make_of_it_and_no_near_copy_passes() -> None:
    wire.clear_record_cache()
    good = [["a", 1, ["b", "c"], [1.0, 2.0]]]
    first = wire.decode(_flood_raw("b", 0, [0.0, 0.0], good), run="run1")
    again = wire.decode(_flood_raw("c", 0, [0.0, 0.0], good), run="run1")
    assert isinstance(first, wire.Flood) and isinstance(again, wire.Flood)
    assert again.records == first.records
    assert again.records[0] == wire.Record("a", 1, frozenset({"b", "c"}), (1.0, 2.0))
    # equal under ==, but not what an encoder writes: each is checked, and refused
    for near in (["a", True, ["b", "c"], [1.0, 2.0]], ["a", 1, ["b", "c"], [True, 2.0]],
                 ["a", 1, ["b", "a"], [1.0, 2.0]], ["a", 1, ["b", ["c"]], [1.0, 2.0]]):  # fmt: skip
        with pytest.raises(wire.WireError, match="malformed|record|position"):
            wire.decode(_flood_raw("b", 0, [0.0, 0.0], [near]), run="run1")
