"""Wire format of a run: one encoder, one validating decoder, and the robot's inbox.

Every message is one msgpack map (``use_bin_type``) with exactly these keys, in this order::

    state     {"v": 3, "type": "state", "run": str, "from": str, "round": int,
               "h": bin}
              or, in a run whose model reads hop profiles (agent/hops.py),
              {"v": 3, "type": "state", "run": str, "from": str, "round": int,
               "h": bin, "ids": [str, ...]}
    agree     {"v": 3, "type": "agree", "run": str, "from": str, "round": int,
               "ids": [str, ...], "values": bin, "degrees": bin, "settled": bool,
               "final": bool}
    flood     {"v": 3, "type": "flood", "run": str, "from": str, "round": int,
               "records": [[str, int, [str, ...]], ...], "start": int, "end": int,
               "acks": [[str, int], ...], "final": bool}
    progress  {"v": 3, "type": "progress", "run": str, "from": str, "round": int}
    result    {"v": 3, "type": "result", "run": str, "from": str, "status": str,
               "rounds": int, "estimate": float | nil, "readout": "local" | "global",
               "h": bin, "agreed": float | nil, "agreed_over": int}

A robot that acts (agent/acting.py: it moves itself) appends two keys to its ``state`` and
``flood`` messages, after all of the above: ``"pos": [float, ...]`` (its position in that
round: 2 or 3 finite numbers) and ``"fiedler": float | nil`` (its component of the unit
Fiedler vector of the weighted Laplacian, agent/radio.py `link_weight`; nil: none yet); and
the records of its flood carry the origin's position as a fourth element, ``[origin, seq,
[links...], [x, y]]``. A message has both keys or neither; a record three elements or four.

``v`` is ``WIRE_VERSION`` (3; version 2 had no ``flood`` message and no ``degrees`` in
``agree``, version 1 no ``agree`` message and no ``agreed``, ``agreed_over`` in ``result``);
``run`` and ``from`` are ids (keys.ID_PATTERN); ``round``
counts from 0 over the T model rounds (``state``, rounds 0..T-1) and then the agreement rounds
(``agree``, rounds T, T+1, ...); ``h`` is a state vector as float64 little-endian, 8 *
hidden_size bytes (800 bytes at hidden size 100). A state's ``ids`` (sorted, the sender's
own included, at most ``MAX_AGREE_IDS``, no id twice) is its ball: the robots it knows within
``round`` hops (agent/hops.py); a robot whose model reads hop profiles drops a state without
``ids`` as ``malformed``, and any other robot one with ``ids``. An agree's ``ids`` and
``values`` (float64 little-endian, 8 bytes per id) are the robots whose readouts the sender
knows, its own included, with those readouts (at most ``MAX_AGREE_IDS``, no id twice), and
``degrees`` those robots' degrees (uint16 little-endian, 2 bytes per id, in the order of
``ids``; 0: not known);
``settled`` false when the sender's previous agreement round had a late neighbour or heard
an unsettled message (its set may still be short of what a fault held back); ``final`` true
on the sender's last agreement message (it
waits for nothing more and sends nothing after it). ``rounds`` is how
many rounds (model and agreement) the sender completed; ``estimate`` its local estimate, null
for a global-readout model (the orchestrator applies the readout to the gathered ``h``);
``agreed`` the team estimate it agreed on (null without agreement) and ``agreed_over`` how many
robots' readouts that mean holds. A ``flood`` (agent/flood.py) carries link-state records
``[origin, seq, [links...]]`` (links sorted, without the origin) of the sender's log entries
``start`` .. ``end`` - 1 still newest of their origin, ``acks`` ``[neighbour, entries held
without a gap]`` sorted by id, and ``final`` on the sender's last message. A message is at
most ``MAX_MESSAGE_BYTES`` long and is put on the key ``key_of(message)`` (agent/keys.py):
``state``, ``agree`` and ``flood`` all on the sender's state key.

`encode` is the only writer and `decode` the only reader; `decode` raises `WireError` whose
``reason`` is one of ``REASONS``. `Inbox` is the receiving robot's side: it decodes states,
drops (and counts) what is malformed, oversized, of another version or run, forged (``from`` is
not the key's robot), not from a neighbour, from a neighbour declared dead, of the wrong
dimension, non-finite, from a neighbour not linked in the message's round (``off_link``: a
moving team, `Inbox.gate`), for a round outside its phase (a state outside 0..T-1, an agree outside
T..T+K-1), stale (a state for an earlier round than the robot's), a duplicate, too far
ahead (``ahead``: MAX_AHEAD rounds or more past the robot's, so what one neighbour can make it
hold is bounded), or dropped by an injected fault (``injected``), and buffers the rest by
round. An agree message for a past
round is not dropped: its readouts are kept for the next merge (`take_late`). It never raises.
"""

from __future__ import annotations

import math
from collections import Counter, deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import msgpack
import numpy as np

from agent import keys
from agent.values import is_int

WIRE_VERSION = 3
MAX_MESSAGE_BYTES = 1 << 16
MAX_AGREE_IDS = 4096
MAX_DEGREE = 65535  # a degree in an agree message is a uint16
#: a state or agree message for a round this far (or further) ahead of the robot's is dropped
#: (``ahead``): a neighbour's buffered future is bounded (MAX_AHEAD messages per neighbour)
MAX_AHEAD = 256
#: the last states of a neighbour declared dead that its inbox holds, to offer again if its
#: token comes back: a state put over a new link can be read before that link's token
HELD_FROM_DEAD = 4
READOUTS = ("local", "global")

#: why a message was dropped, as counted in the robot's log
REASONS = (
    "oversized",
    "malformed",
    "version",
    "foreign",
    "forged",
    "not_neighbor",
    "dead",
    "dimension",
    "nonfinite",
    "bad_round",
    "stale",
    "duplicate",
    "ahead",
    "injected",
    "off_link",
)

_FIELDS = {
    "state": ("v", "type", "run", "from", "round", "h"),
    "state+ids": ("v", "type", "run", "from", "round", "h", "ids"),
    "agree": (
        "v", "type", "run", "from", "round", "ids", "values", "degrees", "settled", "final",
    ),
    "flood": ("v", "type", "run", "from", "round", "records", "start", "end", "acks", "final"),
    "progress": ("v", "type", "run", "from", "round"),
    "result": (
        "v", "type", "run", "from", "status", "rounds", "estimate", "readout", "h",
        "agreed", "agreed_over",
    ),
}  # fmt: skip
#: the two keys a robot that acts appends to its state and flood messages
_ACT = ("pos", "fiedler")


class WireError(ValueError):
    """A message that cannot be accepted; ``reason`` is one of REASONS."""

    def __init__(self, reason: str, detail: str) -> None:
        super().__init__(f"{reason}: {detail}")
        self.reason = reason


@dataclass(frozen=True, eq=False)
class State:
    """A robot's state h(round), sent to its neighbours at the start of that round."""

    run: str
    sender: str
    round: int
    h: np.ndarray
    #: the sender's ball (agent/hops.py), sorted; None in a run whose model reads no hops
    ids: tuple[str, ...] | None = None
    #: a robot that acts: its position in this round, and its Fiedler component (or None)
    pos: tuple[float, ...] | None = None
    fiedler: float | None = None


@dataclass(frozen=True, eq=False)
class Agree:
    """The readouts a robot knows (its own included) in agreement round ``round`` (>= T)."""

    run: str
    sender: str
    round: int
    values: dict[str, float]
    final: bool = False
    settled: bool = True
    #: the robots' degrees, by id (the same ids as ``values``; 0 on the wire: not known)
    degrees: Mapping[str, int] = field(default_factory=dict)


@dataclass(frozen=True)
class Record:
    """A robot's link-state record: its up links, as of sequence number ``seq``."""

    origin: str
    seq: int
    neighbors: frozenset[str]
    #: a robot that acts: the origin's position when it made the record
    pos: tuple[float, ...] | None = None

    def size(self) -> int:
        """About its msgpack size in bytes (for the message budget)."""
        extra = 0 if self.pos is None else 2 + 9 * len(self.pos)
        return 8 + len(self.origin) + sum(len(n) + 1 for n in self.neighbors) + extra


@dataclass(frozen=True, eq=False)
class Flood:
    """One flood message: the sender's log[start:end] (its records still current) and its
    acks: for each neighbour, how much of that neighbour's log it holds without a gap."""

    run: str
    sender: str
    round: int
    records: tuple[Record, ...]
    start: int
    end: int
    acks: Mapping[str, int] = field(default_factory=dict)
    final: bool = False
    pos: tuple[float, ...] | None = None  # a robot that acts (as in `State`)
    fiedler: float | None = None


@dataclass(frozen=True, eq=False)
class Progress:
    """The round a robot has reached (for the orchestrator)."""

    run: str
    sender: str
    round: int


@dataclass(frozen=True, eq=False)
class Result:
    """A robot's outcome: status, rounds completed, local estimate (or None) and final state."""

    run: str
    sender: str
    status: str
    rounds: int
    estimate: float | None
    readout: str
    h: np.ndarray
    agreed: float | None = None
    agreed_over: int = 0


Message = State | Agree | Flood | Progress | Result


def key_of(msg: Message) -> str:
    """The key a message is put on."""
    if isinstance(msg, State | Agree | Flood):
        return keys.state(msg.run, msg.sender)
    if isinstance(msg, Progress):
        return keys.progress(msg.run, msg.sender)
    return keys.result(msg.run, msg.sender)


def _vector_bytes(h: np.ndarray) -> bytes:
    arr = np.asarray(h, dtype="<f8")
    if arr.ndim != 1 or arr.size == 0:
        raise WireError("dimension", f"state must be a non-empty vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise WireError("nonfinite", "state holds NaN or inf")
    return arr.tobytes()


def encode(msg: Message) -> bytes:
    """Serialize a message; raises WireError for a message no decoder would accept."""
    keys.check_id(msg.run, "run id")
    keys.check_id(msg.sender)
    kind = {State: "state", Agree: "agree", Flood: "flood", Progress: "progress", Result: "result"}[
        type(msg)
    ]
    body: dict[str, Any] = {"v": WIRE_VERSION, "type": kind, "run": msg.run, "from": msg.sender}
    if isinstance(msg, State):
        body["round"] = int(msg.round)
        body["h"] = _vector_bytes(msg.h)
        if msg.ids is not None:
            body["ids"] = _ids_out(msg.ids)
        _act_out(body, msg)
    elif isinstance(msg, Agree):
        ids = _ids_out(msg.values)
        body["round"] = int(msg.round)
        body["ids"] = ids
        values = np.fromiter(map(msg.values.__getitem__, ids), dtype=np.float64, count=len(ids))
        body["values"] = _vector_bytes(values)
        degrees = [int(msg.degrees.get(i, 0)) for i in ids]
        if any(not 0 <= d <= MAX_DEGREE for d in degrees):
            raise WireError("malformed", f"a degree outside 0..{MAX_DEGREE}")
        body["degrees"] = np.asarray(degrees, dtype="<u2").tobytes()
        body["settled"] = bool(msg.settled)
        body["final"] = bool(msg.final)
    elif isinstance(msg, Flood):
        body["round"] = int(msg.round)
        body["records"] = [_record_out(r) for r in msg.records]
        if not 0 <= msg.start <= msg.end:
            raise WireError("malformed", f"flood range {msg.start}..{msg.end}")
        body["start"], body["end"] = int(msg.start), int(msg.end)
        acks = _ids_out(msg.acks) if msg.acks else []
        body["acks"] = [[n, int(msg.acks[n])] for n in acks]
        body["final"] = bool(msg.final)
        _act_out(body, msg)
    elif isinstance(msg, Progress):
        body["round"] = int(msg.round)
    else:
        if msg.readout not in READOUTS:
            raise WireError("malformed", f"readout must be one of {READOUTS}")
        if msg.estimate is not None and not np.isfinite(msg.estimate):
            raise WireError("nonfinite", "estimate is NaN or inf")
        body["status"] = str(msg.status)
        body["rounds"] = int(msg.rounds)
        body["estimate"] = None if msg.estimate is None else float(msg.estimate)
        body["readout"] = msg.readout
        body["h"] = _vector_bytes(msg.h)
        if msg.agreed is not None and not np.isfinite(msg.agreed):
            raise WireError("nonfinite", "agreed estimate is NaN or inf")
        body["agreed"] = None if msg.agreed is None else float(msg.agreed)
        body["agreed_over"] = int(msg.agreed_over)
    data: bytes = msgpack.packb(body, use_bin_type=True)
    if len(data) > MAX_MESSAGE_BYTES:
        raise WireError("oversized", f"{len(data)} bytes > {MAX_MESSAGE_BYTES}")
    return data


def _pos_out(pos: Any) -> list[float]:
    out = [float(x) for x in pos]
    if len(out) not in (2, 3) or not all(np.isfinite(out)):
        raise WireError("malformed", "a position must be 2 or 3 finite numbers")
    return out


def _act_out(body: dict[str, Any], msg: State | Flood) -> None:
    """A robot that acts: its position and Fiedler component, as the last two keys."""
    if msg.pos is None:
        if msg.fiedler is not None:
            raise WireError("malformed", "a Fiedler component without a position")
        return
    body["pos"] = _pos_out(msg.pos)
    if msg.fiedler is not None and not np.isfinite(msg.fiedler):
        raise WireError("nonfinite", "fiedler is NaN or inf")
    body["fiedler"] = None if msg.fiedler is None else float(msg.fiedler)


def _pos_in(raw: object) -> tuple[float, ...]:
    # plain loops, no numpy: a moving team's flood message carries a position per record,
    # and np.isfinite on a list was most of its decoding (benchmarks/wire_decode.py)
    if type(raw) is not list or len(raw) not in (2, 3):
        raise WireError("malformed", "a position must be a list of 2 or 3 numbers")
    if not all(type(x) is float or type(x) is int for x in raw):  # a bool is no number
        raise WireError("malformed", "a position must be a list of 2 or 3 numbers")
    out = tuple(map(float, raw))
    if not all(map(math.isfinite, out)):
        raise WireError("nonfinite", "a position holds NaN or inf")
    return out


def _act_in(body: dict[str, Any]) -> tuple[tuple[float, ...] | None, float | None]:
    """(pos, fiedler) of a message of a robot that acts; (None, None) otherwise."""
    if "pos" not in body:
        return None, None
    f = body["fiedler"]
    if f is not None and (isinstance(f, bool) or not isinstance(f, int | float)):
        raise WireError("malformed", "fiedler must be a number or nil")
    if f is not None and not np.isfinite(f):
        raise WireError("nonfinite", "fiedler is NaN or inf")
    return _pos_in(body["pos"]), None if f is None else float(f)


def _ids_out(ids: Any) -> list[str]:
    out = sorted(ids)
    if len(out) > MAX_AGREE_IDS:
        raise WireError("oversized", f"{len(out)} ids > {MAX_AGREE_IDS}")
    if not keys.all_ids(out):
        for i in out:  # the first bad one raises, naming it
            keys.check_id(i)
    return out


def _record_out(rec: Record) -> list[Any]:
    keys.check_id(rec.origin)
    if rec.origin in rec.neighbors:
        raise WireError("malformed", f"record of {rec.origin!r} lists itself")
    out = [rec.origin, int(rec.seq), _ids_out(rec.neighbors)]
    if rec.pos is not None:
        out.append(_pos_out(rec.pos))
    return out


#: records already decoded, by their exact content: on a moving team every neighbour relays
#: the same new records each round, and validating them again was most of a robot's decoding
#: (benchmarks/wire_decode.py). Only content whose types are exact (str, int, a list of
#: floats) is looked up, so a hit is the Record that the checks would have made of it.
_RECORDS: dict[tuple[Any, ...], Record] = {}
RECORD_CACHE_MAX = 1 << 14


def clear_record_cache() -> None:
    """Forget the records decoded so far (benchmarks, tests)."""
    _RECORDS.clear()


def _record_in(raw: object) -> Record:
    key = None
    if type(raw) is list and len(raw) in (3, 4):
        pos = raw[3] if len(raw) == 4 else None
        if (
            type(raw[0]) is str
            and type(raw[1]) is int
            and type(raw[2]) is list
            and (pos is None or (type(pos) is list and all(type(x) is float for x in pos)))
        ):
            key = (raw[0], raw[1], tuple(raw[2]), None if pos is None else tuple(pos))
            try:
                hit = _RECORDS.get(key)
            except TypeError:  # an unhashable link (a list): not a record, checked below
                hit = key = None
            if hit is not None:
                return hit
    rec = _record_checked(raw)
    if key is not None:
        if len(_RECORDS) >= RECORD_CACHE_MAX:
            _RECORDS.clear()
        _RECORDS[key] = rec
    return rec


def _record_checked(raw: object) -> Record:
    if type(raw) is not list or len(raw) not in (3, 4):
        raise WireError("malformed", "a record must be [origin, seq, [ids]] or [.., [x, y]]")
    origin, seq, ids = raw[0], raw[1], raw[2]
    pos = _pos_in(raw[3]) if len(raw) == 4 else None
    if type(origin) is not str or not keys.is_id(origin):
        raise WireError("malformed", f"bad record origin {origin!r}")
    if type(seq) is not int or seq < 0:  # msgpack gives exactly int (a bool is no seq)
        raise WireError("malformed", "a record's seq must be an int >= 0")
    if type(ids) is not list or not keys.all_ids(ids):
        raise WireError("malformed", "a record's links must be a list of robot ids")
    links = frozenset(ids)
    if len(links) != len(ids) or origin in links:
        raise WireError("malformed", f"record of {origin!r} lists a robot twice or itself")
    return Record(origin, seq, links, pos)


def _flood(run: str, sender: str, body: dict[str, Any]) -> Flood:
    round_, start, end = body["round"], body["start"], body["end"]
    if not all(is_int(x) and x >= 0 for x in (round_, start, end)) or start > end:
        raise WireError("malformed", "round, start and end must be ints >= 0, start <= end")
    if not isinstance(body["records"], list) or not isinstance(body["acks"], list):
        raise WireError("malformed", "records and acks must be lists")
    records = tuple(_record_in(r) for r in body["records"])
    acks: dict[str, int] = {}
    for pair in body["acks"]:
        if not (isinstance(pair, list) and len(pair) == 2):
            raise WireError("malformed", "an ack must be [id, int]")
        n, k = pair
        if not isinstance(n, str) or not keys.is_id(n) or n in acks or not is_int(k) or k < 0:
            raise WireError("malformed", "an ack must be [id, int >= 0], no id twice")
        acks[n] = k
    if not isinstance(body["final"], bool):
        raise WireError("malformed", "final must be a boolean")
    pos, fiedler = _act_in(body)
    return Flood(run, sender, round_, records, start, end, acks, body["final"], pos, fiedler)


def _ids_in(raw: object, sender: str) -> list[str]:
    """A received ``ids`` list: robot ids, none twice, the sender's own among them."""
    if not isinstance(raw, list) or not keys.all_ids(raw):
        raise WireError("malformed", "ids must be a list of robot ids")
    if len(set(raw)) != len(raw):
        raise WireError("malformed", "ids lists a robot twice")
    if sender not in raw:
        raise WireError("malformed", "ids lacks the sender")
    return raw


def _vector(raw: object, hidden_size: int | None) -> np.ndarray:
    if not isinstance(raw, bytes):
        raise WireError("malformed", "h is not a byte string")
    if len(raw) == 0 or len(raw) % 8 or (hidden_size is not None and len(raw) != 8 * hidden_size):
        want = "a multiple of 8" if hidden_size is None else str(8 * hidden_size)
        raise WireError("dimension", f"h has {len(raw)} bytes, expected {want}")
    h = np.frombuffer(raw, dtype="<f8").astype(np.float64)
    if not np.all(np.isfinite(h)):
        raise WireError("nonfinite", "h holds NaN or inf")
    return h


def decode(
    payload: bytes | bytearray | memoryview,
    *,
    run: str,
    key: str | None = None,
    hidden_size: int | None = None,
) -> Message:
    """Parse and validate one message of ``run`` (put on ``key``, if given), or raise WireError."""
    return _decode_map(_unpack(payload), run, key, hidden_size)


def _decode_map(
    body: dict[Any, Any], run: str, key: str | None, hidden_size: int | None
) -> Message:
    return _decode_kind(body, run, *_kind_and_sender(body, run, key), hidden_size)


def _decode_kind(
    body: dict[Any, Any], run: str, kind: str, sender: str, hidden_size: int | None
) -> Message:
    """The message of a map whose envelope (`_kind_and_sender`) is checked."""
    if kind == "progress":
        return Progress(run, sender, _round(body))
    if kind == "agree":
        return _agree(run, sender, body)
    if kind == "flood":
        return _flood(run, sender, body)
    h = _vector(body["h"], hidden_size)
    if kind == "state":
        round_ = _round(body)
        ids = tuple(_ids_in(body["ids"], sender)) if "ids" in body else None
        return State(run, sender, round_, h, ids, *_act_in(body))
    return _result(run, sender, body, h)


def _unpack(payload: bytes | bytearray | memoryview) -> dict[Any, Any]:
    """The message's msgpack map, of this wire version (not yet checked any further)."""
    if len(payload) > MAX_MESSAGE_BYTES:
        raise WireError("oversized", f"{len(payload)} bytes > {MAX_MESSAGE_BYTES}")
    try:
        body = msgpack.unpackb(
            bytes(payload),
            raw=False,
            strict_map_key=True,
            max_map_len=16,
            max_array_len=MAX_AGREE_IDS,
        )
    except Exception as exc:  # msgpack raises several unrelated types on junk
        raise WireError("malformed", f"not msgpack ({exc.__class__.__name__})") from None
    if not isinstance(body, dict):
        raise WireError("malformed", "not a msgpack map")
    if body.get("v") != WIRE_VERSION:
        raise WireError("version", f"wire version {body.get('v')!r}, expected {WIRE_VERSION}")
    return body


def _kind_and_sender(body: dict[Any, Any], run: str, key: str | None) -> tuple[str, str]:
    """The message's type and sender, once its fields, run, sender id and key are checked."""
    kind = body.get("type")
    fields = tuple(body)
    if kind in ("state", "flood") and fields[-2:] == _ACT:  # a robot that acts
        fields = fields[:-2]
    if kind not in _FIELDS or (
        fields != _FIELDS[kind] and not (kind == "state" and fields == _FIELDS["state+ids"])
    ):
        raise WireError("malformed", f"unknown type or fields {sorted(map(str, body))}")
    sender, msg_run = body["from"], body["run"]
    if not isinstance(msg_run, str) or not isinstance(sender, str):
        raise WireError("malformed", "run and from must be strings")
    if msg_run != run:
        raise WireError("foreign", f"message of run {msg_run!r}, expected {run!r}")
    if not keys.is_id(sender):
        raise WireError("malformed", f"bad sender id {sender!r}")
    # agree and flood messages go on the state key
    key_kind = "state" if kind in ("agree", "flood") else kind
    if key is not None and keys.parse(run, key) != (key_kind, sender):
        raise WireError("forged", f"sender {sender!r} does not match key {key!r}")
    return kind, sender


def _round(body: dict[str, Any]) -> int:
    if not is_int(body["round"]) or body["round"] < 0:
        raise WireError("malformed", "round must be an int >= 0")
    return int(body["round"])


def _result(run: str, sender: str, body: dict[str, Any], h: np.ndarray) -> Result:
    est, rounds = body["estimate"], body["rounds"]
    if not isinstance(body["status"], str) or not is_int(rounds) or rounds < 0:
        raise WireError("malformed", "status must be a string and rounds an int >= 0")
    if body["readout"] not in READOUTS:
        raise WireError("malformed", f"readout {body['readout']!r} not in {READOUTS}")
    if est is not None and (isinstance(est, bool) or not isinstance(est, int | float)):
        raise WireError("malformed", "estimate must be a number or nil")
    if est is not None and not np.isfinite(est):
        raise WireError("nonfinite", "estimate is NaN or inf")
    estimate = None if est is None else float(est)
    agreed, over = body["agreed"], body["agreed_over"]
    if agreed is not None and (isinstance(agreed, bool) or not isinstance(agreed, int | float)):
        raise WireError("malformed", "agreed must be a number or nil")
    if agreed is not None and not np.isfinite(agreed):
        raise WireError("nonfinite", "agreed is NaN or inf")
    if not is_int(over) or over < 0:
        raise WireError("malformed", "agreed_over must be an int >= 0")
    agreed_value = None if agreed is None else float(agreed)
    return Result(
        run, sender, body["status"], rounds, estimate, body["readout"], h, agreed_value, over
    )


def _agree(run: str, sender: str, body: dict[str, Any]) -> Agree:
    round_ = _round(body)
    ids = _ids_in(body["ids"], sender)
    values = _vector(body["values"], len(ids))
    raw = body["degrees"]
    if not isinstance(raw, bytes):
        raise WireError("malformed", "degrees is not a byte string")
    if len(raw) != 2 * len(ids):
        raise WireError("dimension", f"degrees must be {2 * len(ids)} bytes (uint16 per id)")
    if not isinstance(body["final"], bool) or not isinstance(body["settled"], bool):
        raise WireError("malformed", "final and settled must be booleans")
    values_by_id = dict(zip(ids, values.tolist(), strict=True))
    degrees = dict(zip(ids, np.frombuffer(raw, dtype="<u2").tolist(), strict=True))
    return Agree(run, sender, round_, values_by_id, body["final"], body["settled"], degrees)


class Inbox:
    """A robot's incoming states: validated, deduplicated and buffered by round; never raises."""

    def __init__(
        self,
        *,
        run: str,
        neighbors: frozenset[str],
        hidden_size: int,
        steps: int,
        drop: Callable[[str, int], tuple[int, ...]] | None = None,
        agree_rounds: int = 0,
        hops: bool = False,
        flood: bool = False,
    ) -> None:
        self.run, self.neighbors = run, neighbors
        #: a flood run (agent/flood.py): its model rounds carry `Flood` messages, not states
        self.flood = flood
        #: states carry the sender's ball (agent/hops.py): required, and kept by round
        self.hops = hops
        self._balls: dict[int, dict[str, tuple[str, ...]]] = {}
        #: robots that act: round -> sender -> (position, Fiedler component) of its message
        self._acts: dict[int, dict[str, tuple[tuple[float, ...], float | None]]] = {}
        self.dead: set[str] = set()
        #: the last states of each dead neighbour, dropped as ``dead`` (`_refused`, `revive`)
        self._held: dict[str, deque[tuple[str, bytes]]] = {}
        #: robots that act (agent/acting.py): (sender, round) -> True when the sender cannot
        #: be in range of me in that round; its message is then read for its position only
        #: (`_skimmed`), and ``far_count`` counts those
        self.far: Callable[[str, int], bool] | None = None
        self.far_count = 0
        #: a moving team (agent/moving.py): round -> the neighbours linked in that round;
        #: a message from another neighbour is dropped (``off_link``)
        self.gate: Callable[[int], frozenset[str]] | None = None
        self.hidden_size, self.steps, self.agree_rounds = hidden_size, steps, agree_rounds
        self._drop = drop
        self.round = 0
        self.dropped: Counter[str] = Counter()
        self._buffer: dict[int, dict[str, Any]] = {}
        #: neighbours whose final agreement message arrived, with its round
        self.finished: dict[str, int] = {}
        #: set once the robot's rounds are over: later arrivals are ignored, not counted
        self.closed = False
        #: (sender, round, the indices of the drop rules that dropped it) of every state an
        #: injected fault dropped, in arrival order
        self.injected: list[tuple[str, int, tuple[int, ...]]] = []
        #: round -> senders whose state for it an injected fault dropped: it did arrive, so
        #: the robot does not wait for it (a drop costs no round timeout, and a run with
        #: drops is reproducible from its seed: agent/simulate.py)
        self._discarded: dict[int, set[str]] = {}
        #: readouts (and degrees) from agree messages of rounds already past (a neighbour
        #: catching up): knowledge only grows, so they still count (`take_late`), but not as
        #: heard
        self._late_values: dict[str, float] = {}
        self._late_degrees: dict[str, int] = {}

    def offer(self, key: str, payload: bytes) -> State | Agree | Flood | None:
        """Accept one received payload into the buffer, or count why it was dropped.

        A ``state`` must be for a model round 0..T-1, an ``agree`` for an agreement round
        T..T+K-1 (K = agree_rounds); either is buffered under its round.
        """
        if self.closed:
            return None
        try:
            msg = self._read(key, payload)
            if msg is None:  # a robot out of reach: its position taken, the rest not read
                return None
            if not isinstance(msg, State | Agree | Flood):
                raise WireError("malformed", f"a {type(msg).__name__} on a state key")
            if isinstance(msg, State | Flood) and isinstance(msg, Flood) != self.flood:
                raise WireError("malformed", f"a {type(msg).__name__.lower()} in this run")
            self._check_sender(msg.sender, msg.round)
            if isinstance(msg, State | Flood) and msg.round >= self.steps:
                raise WireError("bad_round", f"state for round {msg.round} >= T = {self.steps}")
            if isinstance(msg, State) and (msg.ids is not None) != self.hops:
                raise WireError("malformed", "state without ids" if self.hops else "state with ids")
            last = self.steps + self.agree_rounds
            if isinstance(msg, Agree) and not self.steps <= msg.round < last:
                raise WireError(
                    "bad_round", f"agree for round {msg.round} not in {self.steps}..{last - 1}"
                )
            if msg.round >= self.round + MAX_AHEAD:
                raise WireError("ahead", f"round {msg.round} >= {self.round} + {MAX_AHEAD}")
            if msg.round < self.round:
                if isinstance(msg, Agree):
                    for robot, value in msg.values.items():
                        if robot not in self._late_values:
                            self._late_values[robot] = value
                            self._late_degrees[robot] = int(msg.degrees.get(robot, 0))
                    if msg.final:
                        self.finished[msg.sender] = msg.round
                    return msg
                raise WireError("stale", f"round {msg.round} < current round {self.round}")
            slot = self._buffer.setdefault(msg.round, {})
            if msg.sender in slot:
                raise WireError("duplicate", f"second state of {msg.sender!r} for {msg.round}")
            hit = () if self._drop is None else self._drop(msg.sender, msg.round)
            if hit:
                self.injected.append((msg.sender, msg.round, hit))
                self._discarded.setdefault(msg.round, set()).add(msg.sender)
                raise WireError("injected", f"dropped by a fault hook ({msg.sender!r})")
        except WireError as exc:
            self._refused(exc.reason, key, payload)
            return None
        except Exception:  # a decoder bug must not take the robot down
            self.dropped["malformed"] += 1
            return None
        slot[msg.sender] = msg.h if isinstance(msg, State) else msg
        if isinstance(msg, State) and msg.ids is not None:
            self._balls.setdefault(msg.round, {})[msg.sender] = msg.ids
        if isinstance(msg, State | Flood) and msg.pos is not None:
            self._acts.setdefault(msg.round, {})[msg.sender] = (msg.pos, msg.fiedler)
        if isinstance(msg, Agree | Flood) and msg.final:
            self.finished[msg.sender] = msg.round
        return msg

    def _read(self, key: str, payload: bytes) -> Message | None:
        """The decoded message, or None when it was skimmed (`_skimmed`)."""
        body = _unpack(payload)
        kind, sender = _kind_and_sender(body, self.run, key)
        if self.far is not None and self._skimmed(body, kind, sender):
            return None
        return _decode_kind(body, self.run, kind, sender, self.hidden_size)

    def _skimmed(self, body: dict[Any, Any], kind: str, sender: str) -> bool:
        """A robot that acts: True when ``body`` (its envelope checked) is a ``state`` or
        ``flood`` message of a round in which its sender cannot be in range (``far``): its
        round, position and Fiedler component are checked and the position kept for that
        round (`acts`, if not past); the rest is not read (counted in ``far_count``)."""
        assert self.far is not None
        if kind not in ("state", "flood") or "pos" not in body:
            return False
        round_ = _round(body)
        if not self.far(sender, round_):
            return False
        pos, fiedler = _act_in(body)
        assert pos is not None
        self._check_sender(sender, round_)
        if self.round <= round_ < self.round + MAX_AHEAD:
            self._acts.setdefault(round_, {})[sender] = (pos, fiedler)
        self.far_count += 1
        return True

    def _check_sender(self, sender: str, round_: int) -> None:
        """A neighbour, not declared dead, and (a moving team) linked in ``round_``."""
        if sender not in self.neighbors:
            raise WireError("not_neighbor", f"{sender!r} is not a neighbour")
        if sender in self.dead:
            raise WireError("dead", f"{sender!r} was declared dead")
        if self.gate is not None and sender not in self.gate(round_):
            raise WireError("off_link", f"{sender!r} is not linked to me in round {round_}")

    def discarded(self, round_: int) -> set[str]:
        """The senders whose state for ``round_`` arrived and an injected fault dropped (a
        live view, like `states`)."""
        return self._discarded.setdefault(round_, set())

    def take_late(self) -> tuple[dict[str, float], dict[str, int]]:
        """The readouts (and degrees) of past-round agree messages received since the last
        call."""
        late, self._late_values = self._late_values, {}
        degrees, self._late_degrees = self._late_degrees, {}
        return late, degrees

    def finished_before(self, sender: str, round_: int) -> bool:
        """True when ``sender``'s final agreement message was for a round before ``round_``:
        it will send nothing for ``round_``."""
        last = self.finished.get(sender)
        return last is not None and last < round_

    def states(self, round_: int) -> dict[str, Any]:
        """What is buffered so far for ``round_``, by sender (a live view): state vectors
        for a model round (`Flood` messages in a flood run), `Agree` messages for an
        agreement round."""
        return self._buffer.setdefault(round_, {})

    def balls(self, round_: int) -> dict[str, tuple[str, ...]]:
        """The balls that came with the states of ``round_`` so far, by sender (hop runs)."""
        return self._balls.get(round_, {})

    def acts(self, round_: int) -> dict[str, tuple[tuple[float, ...], float | None]]:
        """Robots that act: the (position, Fiedler component) of each message of ``round_``
        so far, by sender."""
        return self._acts.get(round_, {})

    def mark_dead(self, sender: str) -> None:
        """From now on drop ``sender``'s states (those already buffered stay: sent before)."""
        self.dead.add(sender)

    def revive(self, sender: str) -> None:
        """``sender``'s token is back: accept its states again (rounds already past stay
        stale), the ones held since it was declared dead first."""
        self.dead.discard(sender)
        for key, payload in self._held.pop(sender, ()):
            self.dropped -= Counter(dead=1)  # (in place) counted again, as what it is now
            self.offer(key, payload)

    def _refused(self, reason: str, key: str, payload: bytes) -> None:
        """Count a dropped state; hold the last few of a dead sender, whose token may be
        back a moment after them (`revive`)."""
        self.dropped[reason] += 1
        parsed = keys.parse(self.run, key) if reason == "dead" else None
        if parsed is not None and parsed[1] is not None:
            held = self._held.setdefault(parsed[1], deque(maxlen=HELD_FROM_DEAD))
            held.append((key, payload))

    def advance(self, round_: int) -> None:
        """Move to ``round_``: older states are forgotten and later arrivals are stale."""
        self.round = round_
        for r in [r for r in self._buffer if r < round_]:
            del self._buffer[r]
        for r in [r for r in self._discarded if r < round_]:
            del self._discarded[r]
        for r in [r for r in self._balls if r < round_]:
            del self._balls[r]
        for r in [r for r in self._acts if r < round_]:
            del self._acts[r]
