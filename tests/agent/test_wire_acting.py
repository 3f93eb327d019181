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
