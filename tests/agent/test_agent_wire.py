"""Wire format and key space: round trips, the documented layout, and every rejection."""

from __future__ import annotations

import math
import random

import msgpack
import numpy as np
import pytest

from agent import keys, wire

RUN, H = "run1", 6


def _state_body(**over: object) -> dict[str, object]:
    body: dict[str, object] = {
        "v": wire.WIRE_VERSION,
        "type": "state",
        "run": RUN,
        "from": "b",
        "round": 1,
        "h": np.arange(H, dtype="<f8").tobytes(),
    }
    body.update(over)
    return body


def _pack(body: dict[str, object]) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def _inbox(**kw: object) -> wire.Inbox:
    args: dict[str, object] = {
        "run": RUN,
        "neighbors": frozenset({"b", "c"}),
        "hidden_size": H,
        "steps": 4,
    }
    args.update(kw)
    return wire.Inbox(**args)  # type: ignore[arg-type]


# -- keys -----------------------------------------------------------------------------------


def test_keys_are_namespaced_by_run_and_parse_back() -> None:
    assert keys.state(RUN, "7") == "gnnl2/run1/state/7"
    assert keys.start(RUN) == "gnnl2/run1/start"
    assert keys.all_of(RUN, "result") == "gnnl2/run1/result/*"
    assert keys.everything(RUN) == "gnnl2/run1/**"
    for kind in keys.ROBOT_KINDS:
        key = getattr(keys, kind)(RUN, "r-1_x")
        assert keys.parse(RUN, key) == (kind, "r-1_x")
    assert keys.parse(RUN, keys.start(RUN)) == ("start", None)
    assert keys.parse("other", keys.state(RUN, "a")) is None
    assert keys.parse(RUN, "gnnl2/run1/bogus/a") is None
    assert keys.parse(RUN, "gnnl2/run1/state/a/b") is None


# "a\n": `$` alone also matches before a final newline, so ids are checked with fullmatch
@pytest.mark.parametrize("bad", ["", "a/b", "a*", "$x", "x" * 65, "a b", "**", "a\n"])
def test_bad_ids_are_refused(bad: str) -> None:
    with pytest.raises(ValueError, match="must match"):
        keys.state(RUN, bad)
    with pytest.raises(ValueError, match="run id"):
        keys.prefix(bad)


@pytest.mark.parametrize(
    "ids",
    [[], ["a"], ["a", "b-1", "_c"], [str(i) for i in range(1000)], ["a\nb"], ["a", "b\n"],
     ["a", ""], ["a\n", "b"], ["x" * 64], ["x" * 65, "a"], ["a", 1], [b"a"], ["a", None],
     ["-a"], ["a b"], ["a", "a*"], ["\n"], ["a", "\nb"]],
)  # fmt: skip
def test_all_ids_says_what_fullmatch_on_each_says(ids: list) -> None:
    """The one-match check of a whole ids list (agreement messages) against the rule."""
    each = all(isinstance(i, str) and keys.ID_PATTERN.fullmatch(i) for i in ids)
    assert keys.all_ids(ids) == each


# -- round trips and layout -------------------------------------------------------------------


def test_state_round_trip_and_documented_layout() -> None:
    h = np.linspace(-1, 1, H)
    data = wire.encode(wire.State(RUN, "b", 3, h))
    assert msgpack.unpackb(data) == _state_body(round=3, h=h.astype("<f8").tobytes())
    assert list(msgpack.unpackb(data)) == ["v", "type", "run", "from", "round", "h"]
    msg = wire.decode(data, run=RUN, key=keys.state(RUN, "b"), hidden_size=H)
    assert isinstance(msg, wire.State) and (msg.sender, msg.round) == ("b", 3)
    np.testing.assert_array_equal(msg.h, h)
    assert len(wire.encode(wire.State(RUN, "b", 0, np.zeros(100)))) < 900


def test_progress_and_result_round_trip() -> None:
    p = wire.decode(wire.encode(wire.Progress(RUN, "a", 5)), run=RUN, key=keys.progress(RUN, "a"))
    assert isinstance(p, wire.Progress) and p.round == 5
    for est, readout in ((0.25, "local"), (None, "global")):
        res = wire.Result(RUN, "a", "done", 8, est, readout, np.ones(H))
        data = wire.encode(res)
        back = wire.decode(data, run=RUN, key=wire.key_of(res), hidden_size=H)
        assert isinstance(back, wire.Result)
        assert (back.status, back.rounds, back.estimate, back.readout) == ("done", 8, est, readout)
        np.testing.assert_array_equal(back.h, np.ones(H))


def test_encoder_refuses_what_no_decoder_accepts() -> None:
    with pytest.raises(wire.WireError, match="nonfinite"):
        wire.encode(wire.State(RUN, "a", 0, np.array([1.0, math.nan])))
    with pytest.raises(wire.WireError, match="dimension"):
        wire.encode(wire.State(RUN, "a", 0, np.zeros((2, 2))))
    with pytest.raises(wire.WireError, match="nonfinite"):
        wire.encode(wire.Result(RUN, "a", "done", 1, math.inf, "local", np.zeros(H)))
    with pytest.raises(ValueError):
        wire.encode(wire.State(RUN, "a/b", 0, np.zeros(H)))


# -- rejections -----------------------------------------------------------------------------

BAD = {
    "oversized": b"\x00" * (wire.MAX_MESSAGE_BYTES + 1),
    "malformed": b"\xc1 not msgpack",
    "malformed-list": _pack([1, 2, 3]),  # type: ignore[arg-type]
    "malformed-missing": _pack({k: v for k, v in _state_body().items() if k != "round"}),
    "malformed-extra": _pack({**_state_body(), "x": 1}),
    "malformed-round-type": _pack(_state_body(round="1")),
    "malformed-round-bool": _pack(_state_body(round=True)),
    "malformed-negative-round": _pack(_state_body(round=-1)),
    "malformed-h-type": _pack(_state_body(h=[0.0] * H)),
    "malformed-sender": _pack(_state_body(**{"from": "b/../c"})),
    "malformed-sender-newline": _pack(_state_body(**{"from": "b\n"})),  # `$` matches before it
    "malformed-type": _pack(_state_body(type="gossip")),
    "version": _pack(_state_body(v=1)),  # the first wire format: no agreement messages
    "version-next": _pack(_state_body(v=wire.WIRE_VERSION + 1)),
    "foreign": _pack(_state_body(run="someone-else")),
    "forged": _pack(_state_body(**{"from": "c"})),  # put on b's key
    "dimension": _pack(_state_body(h=np.zeros(H + 1).tobytes())),
    "dimension-odd": _pack(_state_body(h=b"\x00" * 7)),
    "nonfinite": _pack(_state_body(h=np.array([0, 0, math.nan, 0, 0, 0]).tobytes())),
    "nonfinite-inf": _pack(_state_body(h=np.array([0, 0, 0, 0, 0, -math.inf]).tobytes())),
}


@pytest.mark.parametrize("name", sorted(BAD))
def test_decoder_rejects(name: str) -> None:
    reason = name.split("-")[0]
    with pytest.raises(wire.WireError) as info:
        wire.decode(BAD[name], run=RUN, key=keys.state(RUN, "b"), hidden_size=H)
    assert info.value.reason == reason
    inbox = _inbox()
    assert inbox.offer(keys.state(RUN, "b"), BAD[name]) is None
    assert inbox.dropped == {reason: 1}


def test_result_with_nan_estimate_is_rejected() -> None:
    body = {
        "v": wire.WIRE_VERSION,
        "type": "result",
        "run": RUN,
        "from": "a",
        "status": "done",
        "rounds": 1,
        "estimate": math.nan,
        "readout": "local",
        "h": np.zeros(H).tobytes(),
        "agreed": 0.5,
        "agreed_over": 3,
    }
    with pytest.raises(wire.WireError, match="nonfinite"):
        wire.decode(_pack(body), run=RUN, key=keys.result(RUN, "a"))
    body["estimate"] = 0.5
    assert isinstance(wire.decode(_pack(body), run=RUN, key=keys.result(RUN, "a")), wire.Result)
    for bad, reason in ((math.inf, "nonfinite"), ("x", "malformed"), (True, "malformed")):
        with pytest.raises(wire.WireError, match=reason):
            wire.decode(_pack({**body, "agreed": bad}), run=RUN, key=keys.result(RUN, "a"))
    with pytest.raises(wire.WireError, match="malformed"):
        wire.decode(_pack({**body, "agreed_over": -1}), run=RUN, key=keys.result(RUN, "a"))


# -- agreement messages ---------------------------------------------------------------------


def _agree_body(**over: object) -> dict[str, object]:
    body: dict[str, object] = {
        "v": wire.WIRE_VERSION,
        "type": "agree",
        "run": RUN,
        "from": "b",
        "round": 4,
        "ids": ["a", "b"],
        "values": np.array([0.5, -1.25], dtype="<f8").tobytes(),
        "degrees": b"",
        "settled": True,
        "final": False,
    }
    body.update(over)
    if "degrees" not in over:  # 0 (not known) for every id, uint16 each
        ids = body["ids"]
        body["degrees"] = bytes(2 * len(ids)) if isinstance(ids, list) else b""
    return body


def test_agree_round_trip_and_documented_layout() -> None:
    msg = wire.Agree(RUN, "b", 4, {"b": -1.25, "a": 0.5})
    data = wire.encode(msg)
    assert msgpack.unpackb(data) == _agree_body()  # ids sorted, values in their order
    assert wire.key_of(msg) == keys.state(RUN, "b")
    back = wire.decode(data, run=RUN, key=keys.state(RUN, "b"), hidden_size=H)
    assert isinstance(back, wire.Agree) and back.values == {"a": 0.5, "b": -1.25}
    assert not back.final
    final = wire.decode(wire.encode(wire.Agree(RUN, "b", 5, {"b": 1.0}, final=True)), run=RUN)
    assert isinstance(final, wire.Agree) and final.final
    with_degrees = wire.Agree(RUN, "b", 4, {"b": 1.0, "a": 2.0}, degrees={"a": 3, "b": 700})
    body = msgpack.unpackb(wire.encode(with_degrees))
    assert body["degrees"] == np.array([3, 700], dtype="<u2").tobytes()  # in the ids' order
    back = wire.decode(wire.encode(with_degrees), run=RUN)
    assert isinstance(back, wire.Agree) and back.degrees == {"a": 3, "b": 700}


BAD_AGREE = {
    "malformed-ids": _pack(_agree_body(ids="a,b")),
    "malformed-id": _pack(_agree_body(ids=["a", "b/c"])),
    "malformed-twice": _pack(_agree_body(ids=["b", "b"])),
    "malformed-not-own": _pack(_agree_body(ids=["a", "c"])),
    "malformed-final": _pack(_agree_body(final=1)),
    "malformed-settled": _pack(_agree_body(settled=None)),
    "dimension": _pack(_agree_body(values=np.zeros(3).tobytes())),
    "dimension-degrees": _pack(_agree_body(degrees=bytes(3))),
    "malformed-degrees": _pack(_agree_body(degrees=[1, 2])),
    "nonfinite": _pack(_agree_body(values=np.array([0.0, math.nan]).tobytes())),
    "forged": _pack(_agree_body(**{"from": "c"}, ids=["c"], values=np.zeros(1).tobytes())),
    "oversized": _pack(_agree_body(ids=[f"r{i}" for i in range(wire.MAX_AGREE_IDS + 1)])),
}


@pytest.mark.parametrize("name", sorted(BAD_AGREE))
def test_agree_decoder_rejects(name: str) -> None:
    reason = name.split("-")[0]
    inbox = _inbox(agree_rounds=3)
    assert inbox.offer(keys.state(RUN, "b"), BAD_AGREE[name]) is None
    assert set(inbox.dropped) <= {reason, "malformed"} and sum(inbox.dropped.values()) == 1
    if reason != "oversized":
        assert inbox.dropped == {reason: 1}


def test_inbox_takes_agreement_rounds_only_after_the_model_rounds() -> None:
    inbox = _inbox(agree_rounds=2)  # T = 4: agreement rounds 4 and 5
    key_b = keys.state(RUN, "b")
    assert inbox.offer(key_b, _pack(_agree_body(round=3))) is None  # a model round
    assert inbox.offer(key_b, _pack(_agree_body(round=6))) is None  # past the last
    assert inbox.offer(key_b, _pack(_agree_body(round=5, final=True))) is not None
    assert inbox.offer(key_b, _pack(_agree_body(round=4))) is not None
    assert inbox.states(4)["b"].values == {"a": 0.5, "b": -1.25}
    assert inbox.dropped == {"bad_round": 2}
    assert not inbox.finished_before("b", 5) and inbox.finished_before("b", 6)
    # an agree message for a round already past is knowledge, not a drop
    inbox.advance(5)
    late = _agree_body(round=4, ids=["b", "z"], values=np.array([1.0, 2.0]).tobytes())
    assert inbox.offer(key_b, _pack(late)) is not None
    assert inbox.take_late() == ({"b": 1.0, "z": 2.0}, {"b": 0, "z": 0})
    assert inbox.take_late() == ({}, {})
    assert inbox.dropped == {"bad_round": 2}
    inbox.closed = True  # the robot's rounds are over: nothing more is counted
    assert inbox.offer(key_b, b"junk") is None and inbox.dropped == {"bad_round": 2}


def test_inbox_buffers_future_rounds_and_drops_stale_duplicate_strangers() -> None:
    inbox = _inbox()
    key_b, key_c = keys.state(RUN, "b"), keys.state(RUN, "c")
    assert inbox.offer(key_b, _pack(_state_body(round=2))) is not None  # future: kept
    assert inbox.offer(key_b, _pack(_state_body(round=2))) is None  # duplicate
    assert inbox.offer(key_c, _pack(_state_body(**{"from": "c"}, round=0))) is not None
    stranger = _pack(_state_body(**{"from": "z"}))
    assert inbox.offer(keys.state(RUN, "z"), stranger) is None  # not a neighbour
    assert inbox.offer(key_b, _pack(_state_body(round=4))) is None  # T = 4: rounds 0..3
    progress = wire.encode(wire.Progress(RUN, "b", 0))
    assert inbox.offer(key_b, progress) is None  # a progress message on a state key: forged
    inbox.advance(1)
    assert inbox.offer(key_c, _pack(_state_body(**{"from": "c"}, round=0))) is None  # stale
    assert sorted(inbox.states(2)) == ["b"] and inbox.states(0) == {}
    assert inbox.dropped == {
        "duplicate": 1,
        "not_neighbor": 1,
        "bad_round": 1,
        "forged": 1,
        "stale": 1,
    }


def test_inbox_applies_injected_drops_after_validation() -> None:
    # the predicate names the drop rules that dropped a state (empty: kept)
    inbox = _inbox(drop=lambda sender, r: (0, 2) if sender == "b" and r == 1 else ())
    assert inbox.offer(keys.state(RUN, "b"), _pack(_state_body(round=1))) is None
    assert inbox.offer(keys.state(RUN, "b"), _pack(_state_body(round=2))) is not None
    assert inbox.dropped == {"injected": 1}
    assert inbox.injected == [("b", 1, (0, 2))] and inbox.discarded(1) == {"b"}


def test_inbox_never_raises_on_random_junk() -> None:
    rng = random.Random(0)
    inbox = _inbox()
    valid = _pack(_state_body())
    for i in range(3000):
        if i % 2:
            data = bytes(rng.randrange(256) for _ in range(rng.randrange(64)))
        else:  # flip bytes of a valid message
            buf = bytearray(valid)
            for _ in range(rng.randrange(1, 6)):
                buf[rng.randrange(len(buf))] = rng.randrange(256)
            data = bytes(buf)
        inbox.offer(keys.state(RUN, "b"), data)
    assert sum(inbox.dropped.values()) + len(inbox.states(1)) >= 2999
    assert set(inbox.dropped) <= set(wire.REASONS)
    for h in inbox.states(1).values():
        assert h.shape == (H,) and np.all(np.isfinite(h))


def test_inbox_bounds_what_one_neighbour_can_make_it_buffer() -> None:
    """A round MAX_AHEAD or more past the robot's is dropped (``ahead``): a hostile (or
    runaway) neighbour fills at most MAX_AHEAD slots, one per round."""
    steps = 10 * wire.MAX_AHEAD
    inbox = _inbox(steps=steps)
    key = keys.state(RUN, "b")
    for r in range(steps):
        inbox.offer(key, _pack(_state_body(round=r)))
    assert inbox.dropped["ahead"] == steps - wire.MAX_AHEAD
    assert sum(len(slot) for slot in inbox._buffer.values()) == wire.MAX_AHEAD
    inbox.advance(5 * wire.MAX_AHEAD)  # the robot moved on: later rounds are welcome again
    assert inbox.offer(key, _pack(_state_body(round=5 * wire.MAX_AHEAD + 1))) is not None


# -- states that carry the sender's ball (agent/hops.py) -------------------------------------


def test_a_state_with_its_ball_round_trips_in_the_documented_layout() -> None:
    h = np.linspace(-1, 1, H)
    data = wire.encode(wire.State(RUN, "b", 2, h, ("c", "b", "a")))
    body = msgpack.unpackb(data)
    assert list(body) == ["v", "type", "run", "from", "round", "h", "ids"]
    assert body["ids"] == ["a", "b", "c"]  # sorted
    msg = wire.decode(data, run=RUN, key=keys.state(RUN, "b"), hidden_size=H)
    assert isinstance(msg, wire.State) and msg.ids == ("a", "b", "c")
    assert wire.decode(wire.encode(wire.State(RUN, "b", 2, h)), run=RUN).ids is None  # type: ignore[union-attr]


@pytest.mark.parametrize(
    ("ids", "why"),
    [(["a", "a", "b"], "twice"), (["a", "c"], "lacks the sender"), (["b", "x/y"], "robot ids"),
     ("b", "robot ids"), ([1, "b"], "robot ids"), (["b", "c\n"], "robot ids")],
)  # fmt: skip
def test_a_bad_ball_is_refused(ids: object, why: str) -> None:
    with pytest.raises(wire.WireError, match=why) as err:
        wire.decode(_pack(_state_body(ids=ids)), run=RUN, hidden_size=H)
    assert err.value.reason == "malformed"


def test_an_inbox_takes_balls_only_in_a_hop_run_and_keeps_them_by_round() -> None:
    key_b, key_c = keys.state(RUN, "b"), keys.state(RUN, "c")
    hop = _inbox(hops=True)
    assert hop.offer(key_b, _pack(_state_body())) is None  # no ball: malformed here
    assert hop.offer(key_b, _pack(_state_body(ids=["a", "b"]))) is not None
    assert hop.offer(key_c, _pack(_state_body(**{"from": "c"}, ids=["c"]))) is not None
    assert hop.balls(1) == {"b": ("a", "b"), "c": ("c",)} and set(hop.states(1)) == {"b", "c"}
    assert hop.dropped == {"malformed": 1}
    hop.advance(2)
    assert hop.balls(1) == {}
    plain = _inbox()
    assert plain.offer(key_b, _pack(_state_body(ids=["b"]))) is None  # a ball: malformed
    assert plain.dropped == {"malformed": 1} and plain.balls(1) == {}
