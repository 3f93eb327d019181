"""The run record: summary.json as typed records, its one writer and its one reader.

    summary = load_summary("runs/<run-id>/summary.json")   # a RunSummary, checked
    summary.status, summary.mae, summary.robot(3).estimate, summary.robot(3)["estimate"]

`RunSummary` and the records in it are frozen dataclasses; their fields are the JSON keys,
in the order they are written. `write_summary` writes one (after the picture: a run writes its
summary once); `load_summary` reads one back and refuses a file of another format or version,
an unknown key, a missing key or a value of the wrong type. Every record is also readable by
key (``summary["timings"]["total_s"]``: the field's JSON value), as the JSON file is.
`json_schema()` is the JSON Schema of the same records; schemas/summary-v4.schema.json is its
text (`python scripts/summary_schema.py` writes it; a test keeps the two equal).

The per-fault entries (``faults``: orchestrator/results/assemble.py ``_faults``) and the network
record (``network``: orchestrator/netns/network.py) are loosely typed mappings.
"""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

SUMMARY_FORMAT: Literal["gnnl2-run-summary"] = "gnnl2-run-summary"
SUMMARY_VERSION = 4
SCHEMA_ID = f"urn:gnnl2:run-summary:v{SUMMARY_VERSION}"

RunStatus = Literal["ok", "degraded", "failed", "not-ready", "timeout", "interrupted"]
RobotStatus = Literal["done", "killed", "not-ready", "crashed", "timeout", "interrupted", "stopped"]

#: run status -> orchestrator exit status (2 is bad input, before anything runs)
EXIT_STATUS: dict[str, int] = {
    "ok": 0,
    "failed": 1,
    "not-ready": 3,
    "timeout": 4,
    "degraded": 5,
    "interrupted": 130,
}

Interval = tuple[float, float]  # [lo, hi]


class SummaryError(ValueError):
    """A summary file that is not a valid summary of this format and version."""


class _Record:
    """Read access by key, as in the JSON file: ``record["field"]`` is the field's JSON value."""

    def __getitem__(self, key: str) -> Any:
        if key not in _names(type(self)):
            raise KeyError(key)
        return to_json(getattr(self, key))

    def get(self, key: str, default: Any = None) -> Any:
        return self[key] if key in _names(type(self)) else default

    def __contains__(self, key: object) -> bool:
        return key in _names(type(self))

    def keys(self) -> Iterator[str]:
        return iter(_names(type(self)))


def _names(cls: type) -> tuple[str, ...]:
    return tuple(f.name for f in dataclasses.fields(cls))


@dataclass(frozen=True)
class TopologyInfo(_Record):
    """The topology as run: its name, its file (``<memory>`` when built in Python), its size."""

    name: str
    file: str
    robots: int
    links: int


@dataclass(frozen=True)
class EstimatorInfo(_Record):
    """What estimated: ``gnn``, ``classical`` or ``flood``; the readout; T (the model rounds,
    the flood's most rounds)."""

    name: str
    readout: str | None
    steps: int


@dataclass(frozen=True)
class WeightsInfo(_Record):
    """The weights file; ``auto``: why ``--weights auto`` chose it (null when named)."""

    file: str
    readout: str
    steps: int
    auto: str | None


def _is_union(tp: Any) -> bool:
    return typing.get_origin(tp) in (typing.Union, types.UnionType)


def _json_type(tp: Any) -> Any:
    """A run option's type as summary.json holds it: a path is its string."""
    if tp is Path:
        return str
    if _is_union(tp):
        return typing.Union[tuple(_json_type(a) for a in typing.get_args(tp))]  # noqa: UP007
    return tp


#: run options added within version 4 after its schema was published: a summary written
#: before them lacks their key, and reads with the option's default (not required)
OPTIONS_ADDED = ("hosts", "duration_s", "controller", "policy", "lockstep")


def _options_record() -> type:
    """The options record: one field per RunOptions field (orchestrator/options.py declares
    each option once; the summary records every one), ``router`` the endpoint the run used;
    the `OPTIONS_ADDED` have their default."""
    from orchestrator.options import RunOptions

    hints = typing.get_type_hints(RunOptions)
    return dataclasses.make_dataclass(
        "OptionsInfo",
        [
            (f.name, _json_type(hints[f.name]))
            if f.name not in OPTIONS_ADDED
            else (f.name, _json_type(hints[f.name]), dataclasses.field(default=f.default))
            for f in dataclasses.fields(RunOptions)
        ],
        bases=(_Record,),
        frozen=True,
        kw_only=True,
        namespace={
            "__doc__": "Every run option as the run took it (RunOptions, defaults "
            "filled in); ``router``: the endpoint the run used."
        },
    )


if typing.TYPE_CHECKING:

    class OptionsInfo(_Record):
        """Every RunOptions field (built from RunOptions at import)."""

        def __init__(self, **values: Any) -> None: ...

else:
    OptionsInfo = _options_record()


@dataclass(frozen=True)
class GroupInfo(_Record):
    """Robots that ended up connected to each other, their lambda_2, and the upper bound on
    it that their hop levels and degrees prove (agent/bounds.py; null for a group of one)."""

    robots: tuple[str, ...]
    lambda2: float
    upper_bound: float | None = None  # absent in summaries written before it


@dataclass(frozen=True)
class Scoring(_Record):
    """What the robots are scored against; ``why``: null when that is the whole team."""

    groups: tuple[GroupInfo, ...]
    why: str | None


@dataclass(frozen=True)
class Spread(_Record):
    """Median, 90th percentile and largest over robots (null without a value)."""

    median: float | None
    p90: float | None
    max: float | None


@dataclass(frozen=True)
class RunWarning(_Record):
    """One warning (orchestrator/results/trust.py): its kind, its line, the robots it names."""

    kind: str
    message: str
    robots: tuple[str, ...]


@dataclass(frozen=True)
class Intervals(_Record):
    """The error bars (agent/interval.py; nulls without a calibrated weights file); the agreed
    one's upper end cut at the team's proven upper bound where it falls inside it."""

    agreed: Interval | None
    agreed_rel_halfwidth: float | None
    local_rel_halfwidth_median: float | None
    local_coverage: float | None
    cut_at_bound: bool = False  # absent in summaries written before it: not cut


@dataclass(frozen=True)
class TeamTraffic(_Record):
    """Messages and payload bytes on the state keys, summed over robots."""

    sent_msgs: int
    sent_bytes: int
    recv_msgs: int
    recv_bytes: int


@dataclass(frozen=True)
class Traffic(_Record):
    """The team's traffic; a robot's median sent bytes; the median of the robots' median
    message and the largest message."""

    team: TeamTraffic
    sent_bytes_per_robot_median: float | None
    msg_bytes_median: float | None
    msg_bytes_max: int | None


@dataclass(frozen=True)
class RobotTraffic(_Record):
    """One robot's traffic, from its final record (docs/protocol.md)."""

    sent_msgs: int
    sent_bytes: int
    recv_msgs: int
    recv_bytes: int
    msg_bytes_median: float | None
    msg_bytes_max: int | None


@dataclass(frozen=True)
class Surviving(_Record):
    """The topology without the lost robots: its lambda_2 and the MAE against it."""

    robots: tuple[str, ...]
    lost: tuple[str, ...]
    links: int
    connected: bool
    lambda2: float
    mae: float | None


@dataclass(frozen=True)
class Agreement(_Record):
    """The agreed team estimate: the cap on its rounds, how many robots agreed, their mean,
    max - min over them, its MAE against each robot's truth, the interval most robots hold."""

    rounds: int
    robots: int
    estimate: float | None
    spread: float | None
    mae: float | None
    interval: Interval | None


@dataclass(frozen=True)
class ByRound(_Record):
    """Per model round in which robots logged an estimate: the MAE against true_lambda2 and
    how many robots (parallel lists)."""

    round: tuple[int, ...]
    mae: tuple[float, ...]
    robots: tuple[int, ...]


def _motion_record() -> type:
    """The motion record: one field per agent/world.py `MotionOptions` field, as the run took
    it (its defaults filled in)."""
    from agent.world import MotionOptions

    hints = typing.get_type_hints(MotionOptions)
    return dataclasses.make_dataclass(
        "MotionInfo",
        [(f.name, _json_type(hints[f.name])) for f in dataclasses.fields(MotionOptions)],
        bases=(_Record,),
        frozen=True,
        kw_only=True,
        namespace={"__doc__": "How a moving team moved: every motion option as the run took it."},
    )


if typing.TYPE_CHECKING:

    class MotionInfo(_Record):
        """Every MotionOptions field (built from MotionOptions at import)."""

        motion: str | None

        def __init__(self, **values: Any) -> None: ...

else:
    MotionInfo = _motion_record()


@dataclass(frozen=True)
class TimelineInfo(_Record):
    """A moving run, round by round (parallel lists, one entry per round the world planned):
    its time, links and true lambda_2 (0 when disconnected), whether its graph had stayed the
    same for D + 1 rounds (``settled``, D its hop diameter), how many robots held an estimate,
    their median, the value they all held when they held the same one (``agreed``), the
    interval where the run gives one, and the median's error (relative; absolute when the
    team is disconnected)."""

    round: tuple[int, ...]
    t_s: tuple[float, ...]
    links: tuple[int, ...]
    lambda2: tuple[float, ...]
    connected: tuple[bool, ...]
    settled: tuple[bool, ...]
    robots: tuple[int, ...]
    median: tuple[float | None, ...]
    agreed: tuple[float | None, ...]
    lo: tuple[float | None, ...]
    hi: tuple[float | None, ...]
    error: tuple[float | None, ...]


@dataclass(frozen=True)
class MissionInfo(_Record):
    """A team that acts (orchestrator/acting.py): its mission and how it went, from the
    positions its robots logged. ``connected``: the share of rounds whose graph (over the
    robots still running) is connected, ``longest_disconnected`` the most rounds in a row it
    was not; ``min_lambda2``: the least true lambda_2 over the
    rounds, unweighted, and ``min_weighted_lambda2`` the weighted one (what the robots
    estimate); ``goal_time_s``: when every running robot was within ``tolerance`` of its goal
    (null: never); ``reached``: the share of running robots at their goal at the end;
    ``path_mean`` and ``path_max``: the robots' path lengths; ``modes``: robot-rounds in each
    controller mode (goal, connect, reconnect)."""

    name: str
    source: str
    controller: str
    robots: int
    range: float
    speed: float
    tolerance: float
    connected: float
    longest_disconnected: int
    min_lambda2: float
    min_weighted_lambda2: float
    goal_time_s: float | None
    reached: float
    path_mean: float
    path_max: float
    modes: dict[str, int]


@dataclass(frozen=True)
class Tracking(_Record):
    """How the robots' median estimate tracked the true lambda_2 over a moving run's rounds:
    the rounds, link changes and rounds disconnected; the relative error over the connected
    rounds with an estimate (all, and those whose graph had settled), the absolute error over
    the disconnected ones, the agreed value's relative error, and the share of connected
    rounds within 10 %."""

    rounds: int
    changes: int
    connected_rounds: int
    disconnected_rounds: int
    scored_rounds: int
    rel_error: Spread
    settled_rounds: int
    settled_rel_error: Spread
    disconnected_abs_error: Spread
    agreed_rel_error: Spread
    within_10pct: float | None


@dataclass(frozen=True)
class Security(_Record):
    """TLS and ACL (false with --insecure), the credentials and what was kept of them."""

    tls: bool
    acl: bool
    credentials: str | None
    credentials_s: float | None
    keys_kept: bool
    keys_removed: int


@dataclass(frozen=True)
class Envelope(_Record):
    """The weights file's training envelope and whether the team is outside it."""

    outside: bool
    reasons: tuple[str, ...]
    trained_on: dict[str, Any] | None


@dataclass(frozen=True)
class Timings(_Record):
    """Seconds of each phase, the median round, the robots' resident memory."""

    spawn_s: float | None
    ready_s: float | None
    rounds_s: float | None
    round_median_ms: float | None
    total_s: float
    rss_mb_mean: float | None
    rss_mb_max: float | None


@dataclass(frozen=True)
class RobotSummary(_Record):
    """One robot: how it ended, its estimates and their errors, its counts, its process."""

    status: RobotStatus
    estimate: float | None
    truth: float | None  # the lambda_2 of its group; null for a lost robot
    error: float | None
    rel_error: float | None
    rounds_completed: int
    agreed: float | None
    agreed_over: int
    agreed_error: float | None
    agreed_rel_error: float | None
    interval: Interval | None
    agreed_interval: Interval | None
    covered: bool | None
    agreed_covered: bool | None
    traffic: RobotTraffic | None
    closed: bool | None  # flood only
    exact_round: int | None  # flood only
    missing: int
    late: int
    dead_neighbors: tuple[str, ...]
    dropped: dict[str, int]
    final_status: str | None
    pid: int | None
    exit_code: int | None
    exit_signal: str | None
    stopped_by: str | None
    ready_s: float | None
    round_ms_median: float | None
    rss_mb: float | None
    remote: bool
    why: str | None  # why it never got ready (orchestrator/reach.py); null otherwise
    log: str
    output: str
    command: tuple[str, ...]


@dataclass(frozen=True)
class RunSummary(_Record):
    """summary.json: the whole record of one run (docs/orchestrator.md lists every field)."""

    format: Literal["gnnl2-run-summary"]
    version: int
    run_id: str
    status: RunStatus
    exit_status: int
    run_dir: Path
    topology: TopologyInfo
    estimator: EstimatorInfo
    weights: WeightsInfo | None
    options: OptionsInfo
    true_lambda2: float
    scored_against: Scoring
    rel_error: Spread
    agreed_rel_error: Spread
    warnings: tuple[RunWarning, ...]
    interval: Intervals
    traffic: Traffic
    surviving: Surviving
    mae: float | None
    paper_l1: float | None
    estimated: int
    team_estimate: float | None
    agreement: Agreement
    by_round: ByRound
    security: Security
    network: dict[str, Any] | None
    envelope: Envelope
    faults: tuple[dict[str, Any], ...]
    dropped: dict[str, int]
    timings: Timings
    leftover_pids: tuple[int, ...]
    picture: str | None
    robots: dict[str, RobotSummary]
    #: a moving run (--motion): the motion, every round's graph and estimates, the tracking
    #: error; null for a static run (and absent in summaries written before them)
    motion: MotionInfo | None = None
    timeline: TimelineInfo | None = None
    tracking: Tracking | None = None
    #: a moving run's pictures (the paths of tracking.png and snapshots.png), null when not
    #: drawn (a static run, no matplotlib, ``picture`` off)
    tracking_picture: str | None = None
    snapshots_picture: str | None = None
    #: a team that acts (--controller): its mission's outcome, and paths.png (every
    #: robot's path, start and goal); null otherwise
    mission: MissionInfo | None = None
    paths_picture: str | None = None

    # -- the Python API's accessors ----------------------------------------------------------
    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def robot(self, rid: str | int) -> RobotSummary:
        return self.robots[str(rid)]

    @property
    def lost(self) -> list[str]:
        return list(self.surviving.lost)

    @property
    def estimates(self) -> dict[str, float | None]:
        return {rid: r.estimate for rid, r in self.robots.items()}

    def statuses(self) -> dict[str, str]:
        return {rid: r.status for rid, r in self.robots.items()}

    @property
    def path(self) -> Path:
        """Where this summary is written: ``run_dir/summary.json``."""
        return Path(self.run_dir) / "summary.json"

    def to_dict(self) -> dict[str, Any]:
        """The JSON form (what summary.json holds)."""
        out = to_json(self)
        assert isinstance(out, dict)
        return out

    def to_json_text(self) -> str:
        """summary.json's exact text."""
        return json.dumps(self.to_dict(), indent=2) + "\n"


#: the Python API's name for it (orchestrator.Summary)
Summary = RunSummary


# -- one writer, one reader -----------------------------------------------------------------
def write_summary(path: Path, summary: RunSummary) -> Path:
    """Write ``summary`` to ``path`` atomically (a temporary file, then a rename)."""
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(summary.to_json_text())
    tmp.replace(path)
    return path


def load_summary(path: str | Path) -> RunSummary:
    """Read a summary.json; SummaryError (one line naming the file) when it is not one."""
    try:
        data = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise SummaryError(f"{path}: not a readable summary: {exc}") from None
    try:
        return from_dict(data)
    except SummaryError as exc:
        raise SummaryError(f"{path}: {exc}") from None


def from_dict(data: Any) -> RunSummary:
    """The typed record of a summary's JSON form, checked field by field."""
    if not isinstance(data, dict):
        raise SummaryError("not a JSON object")
    if data.get("format") != SUMMARY_FORMAT:
        raise SummaryError(f"format {data.get('format')!r}, not {SUMMARY_FORMAT!r}")
    if data.get("version") != SUMMARY_VERSION:
        raise SummaryError(f"version {data.get('version')!r}; this reader reads {SUMMARY_VERSION}")
    out = _from_json(RunSummary, data, "summary")
    assert isinstance(out, RunSummary)
    for i, entry in enumerate(out.faults):
        missing = [k for k in _FAULT_ENTRY["required"] if k not in entry]
        if missing:
            raise SummaryError(f"summary.faults[{i}]: missing key(s) {', '.join(missing)}")
    return out


# -- the type walk (JSON form, reading, schema) ---------------------------------------------
def to_json(value: Any) -> Any:
    """The JSON value of a record, a container of records, a path or a plain value."""
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        return {f.name: to_json(getattr(value, f.name)) for f in dataclasses.fields(value)}
    if isinstance(value, Mapping):
        return {str(k): to_json(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_json(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


_hints: dict[type, dict[str, Any]] = {}


def _fields(cls: type) -> dict[str, Any]:
    if cls not in _hints:
        hints = typing.get_type_hints(cls)
        _hints[cls] = {f.name: hints[f.name] for f in dataclasses.fields(cls)}
    return _hints[cls]


def _from_json(tp: Any, value: Any, where: str) -> Any:
    """``value`` read as type ``tp`` (a record, an optional, a literal, a tuple, a dict or a
    plain value); ``where``: its place in the summary, for the SummaryError."""
    if tp is Any:
        return value
    if _is_union(tp):
        return _optional_from_json(tp, value, where)
    origin = typing.get_origin(tp)
    if origin is Literal:
        if value not in typing.get_args(tp):
            raise _bad(where, f"{value!r} is not one of {', '.join(map(str, typing.get_args(tp)))}")
        return value
    if dataclasses.is_dataclass(tp):
        return _record_from_json(tp, value, where)
    if origin is tuple:
        return _tuple_from_json(tp, value, where)
    if origin is dict:
        _, val_t = typing.get_args(tp)
        if not isinstance(value, dict):
            raise _bad(where, "not an object")
        return {str(k): _from_json(val_t, v, f"{where}.{k}") for k, v in value.items()}
    return _plain_from_json(tp, value, where)


def _bad(where: str, what: str) -> SummaryError:
    return SummaryError(f"{where}: {what}")


def _optional_from_json(tp: Any, value: Any, where: str) -> Any:
    args = typing.get_args(tp)
    if value is None and type(None) in args:
        return None
    (inner,) = [a for a in args if a is not type(None)]
    return _from_json(inner, value, where)


def _record_from_json(tp: Any, value: Any, where: str) -> Any:
    """A record: an object with exactly its fields."""
    if not isinstance(value, dict):
        raise _bad(where, "not an object")
    fields = _fields(tp)
    extra = sorted(set(value) - set(fields))
    if extra:
        raise _bad(where, f"unknown key(s) {', '.join(extra)}")
    missing = [k for k in _required(tp) if k not in value]
    if missing:
        raise _bad(where, f"missing key(s) {', '.join(missing)}")
    return tp(
        **{k: _from_json(t, value[k], f"{where}.{k}") for k, t in fields.items() if k in value}
    )


def _required(tp: Any) -> list[str]:
    """A record's keys that must be there: all but those with a default (`OPTIONS_ADDED`)."""
    return [
        f.name
        for f in dataclasses.fields(tp)
        if f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING
    ]


def _tuple_from_json(tp: Any, value: Any, where: str) -> tuple[Any, ...]:
    """A tuple: a list, of any length (``tuple[X, ...]``) or of exactly its types' count."""
    args = typing.get_args(tp)
    if not isinstance(value, list):
        raise _bad(where, "not a list")
    if len(args) == 2 and args[1] is Ellipsis:
        return tuple(_from_json(args[0], v, f"{where}[{i}]") for i, v in enumerate(value))
    if len(value) != len(args):
        raise _bad(where, f"not {len(args)} values")
    return tuple(
        _from_json(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value, strict=True))
    )


def _plain_from_json(tp: Any, value: Any, where: str) -> Any:
    """A path (from a string), a bool, an int (a float with no fraction is one, as in the
    schema), a float (an int is one too) or a string."""
    if tp is Path:
        if not isinstance(value, str):
            raise _bad(where, "not a string")
        return Path(value)
    if tp is bool:
        ok = isinstance(value, bool)
    elif tp is int:  # 3.0 is an integer to JSON Schema (draft 2020-12), so to this reader
        if isinstance(value, float) and value.is_integer():
            value = int(value)
        ok = isinstance(value, int) and not isinstance(value, bool)
    elif tp is float:
        ok = isinstance(value, int | float) and not isinstance(value, bool)
    elif tp is str:
        ok = isinstance(value, str)
    else:
        raise TypeError(f"{where}: no reader for {tp!r}")
    if not ok:
        raise _bad(where, f"{value!r} is not a {tp.__name__}")
    return value


_JSON_TYPES = {bool: "boolean", int: "integer", float: "number", str: "string", Path: "string"}

#: the per-fault entries are engineer-shaped in assemble.py: these keys always, others allowed
_FAULT_ENTRY: dict[str, Any] = {
    "type": "object",
    "required": ["index", "kind", "fault", "description", "plan", "fired"],
    "properties": {
        "index": {"type": "integer"},
        "kind": {"type": "string"},
        "fault": {"type": "object"},
        "description": {"type": "string"},
        "plan": {"type": "string"},
        "fired": {"type": "array", "items": {"type": "object"}},
    },
}


def _schema(tp: Any, where: str = "") -> dict[str, Any]:
    if where == "faults":
        return {"type": "array", "items": _FAULT_ENTRY}
    if tp is Any:
        return {}
    if _is_union(tp):
        (inner,) = [a for a in typing.get_args(tp) if a is not type(None)]
        return {"anyOf": [_schema(inner, where), {"type": "null"}]}
    origin = typing.get_origin(tp)
    if origin is Literal:
        return {"enum": list(typing.get_args(tp))}
    if dataclasses.is_dataclass(tp):
        fields = _fields(tp)  # type: ignore[arg-type]
        doc = " ".join((tp.__doc__ or "").split())
        return {
            "type": "object",
            "description": doc,
            "additionalProperties": False,
            "required": _required(tp),
            "properties": {k: _schema(t, k) for k, t in fields.items()},
        }
    if origin is tuple:
        args = typing.get_args(tp)
        if len(args) == 2 and args[1] is Ellipsis:
            return {"type": "array", "items": _schema(args[0])}
        n = len(args)
        return {
            "type": "array",
            "prefixItems": [_schema(a) for a in args],
            "minItems": n,
            "maxItems": n,
        }
    if origin is dict:
        _, val_t = typing.get_args(tp)
        return {"type": "object", "additionalProperties": _schema(val_t)}
    return {"type": _JSON_TYPES[tp]}


def json_schema() -> dict[str, Any]:
    """The JSON Schema (draft 2020-12) of summary.json, from the records above."""
    body = _schema(RunSummary)
    body["properties"]["format"] = {"const": SUMMARY_FORMAT}
    body["properties"]["version"] = {"const": SUMMARY_VERSION}
    return {
        "$schema": "https://json-schema.org/draft/2020-12/schema",
        "$id": SCHEMA_ID,
        "title": f"gnn-lambda2 run summary, version {SUMMARY_VERSION}",
        **body,
    }


def schema_text() -> str:
    """schemas/summary-v<N>.schema.json's exact text."""
    return json.dumps(json_schema(), indent=2) + "\n"
