"""The exported weights file: one writer, one validating reader, no torch needed.

Byte layout (all integers little-endian), format version 3 (the one written)::

    offset    size  field
    0         8     magic  b"L2GNNWTS"
    8         4     u32 format version (this module reads versions 1..FORMAT_VERSION)
    12        4     u32 header length H
    16        H     header: UTF-8 JSON object
    16+H      P     payload: the tensors, float32 little-endian, C order, back to back
    16+H+P    32    SHA-256 of bytes 0 .. 16+H+P (magic, version, header and payload)

Version 1 is the same without the trailing 32 bytes: its checksum (``payload_sha256``)
covers the payload only. Version 2 has no ``interval``. All three are read.

The header holds::

    {"config": {...model config: ModelConfig.to_dict()...},
     "provenance": {...free-form: data generator, epochs, validation error...},
     "envelope": {...what the model was trained on, see ENVELOPE_KEYS...} | null,
     "interval": {...a calibration of error bars, agent/interval.py...} | null,   (version 3)
     "tensors": [{"name": str, "shape": [int, ...], "offset": int, "nbytes": int}, ...],
     "payload_nbytes": int,
     "payload_sha256": str}

``kind`` (optional, any version): what the file holds. Absent (every estimator file, so
their bytes are unchanged) or ``"estimator"``: the lambda_2 GNN below, read by
`load_weights`. ``"policy"``: a learned controller (agent/policy.py, docs/policy.md), read by
agent/policy.py `load_policy` through the same container reader (`read_container`,
`read_tensors`); its ``config`` is agent/policy.py's `PolicyConfig` (feature names, layer
sizes, the control constants it was trained under), ``envelope`` and ``interval`` are null.
Each reader refuses the other kind in one line; any other kind is refused. The rest of this
docstring is about estimator files.

``config`` has the keys of `ModelConfig.to_dict`: ``hidden_size``, ``steps``, ``readout``,
``readout_hidden``, ``features``, ``gate_order``, ``global_pool``, ``aggregation``, ``output``
and, only when not empty, ``readout_inputs`` (``["hops"]``: the readout MLP reads h(T)
followed by the robot's hop profile, T + 4 values defined in agent/hops.py, so
``readout.hidden.weight`` is [readout_hidden, hidden_size + T + 4]; local readouts only; the
robots' states then carry their balls, docs/protocol.md) and ``team_readout`` (``true``: four
more tensors ``team.hidden.weight``, ``team.hidden.bias``, ``team.out.weight``,
``team.out.bias``, shaped as the ``readout.*`` ones: a second readout MLP whose mean over the
robots is the team estimate the agreement computes). Any other key is refused.

``envelope`` (version 2; absent in version 1, where `Weights.envelope` derives it from the
provenance's training data) is ``{"sizes": [lo, hi], "mean_degree": [lo, hi], "degree":
[lo, hi], "families": [str, ...]}``: the team sizes, mean degrees, robot degrees and graph
families of the training set, measured on it.

``interval`` (version 3; null or absent: the model reports no interval) is the
calibration agent/interval.py documents and checks: residual quantiles of ln lambda_2 by
team size and readout spread (the agreed estimate) and by team size and hop coverage (each
robot's own), at a level such as 0.9.

The tensors tile the payload: listed in the config's order, back to back from offset 0, so
no two share bytes and none is left over.

`write_weights` is the only writer and `load_weights` the only reader. The reader
opens only a regular file of at most ``MAX_FILE_BYTES`` (256 MiB; a FIFO or a device such
as /dev/zero is refused without blocking, agent/files.py), then checks magic, version,
lengths, the checksums, every header field's type and range (`ModelConfig` validates its
own: ``steps`` an int in 1..MAX_STEPS, ``readout`` a known name, ...), every tensor's name,
shape, offset and size against the config, and finiteness; any failure raises
`WeightsError` whose message is one line naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import json
import struct
from collections.abc import Callable, Container, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agent.files import read_regular_file
from agent.hops import READOUT_INPUTS
from agent.hops import width as hop_width
from agent.interval import Calibration
from agent.values import is_int

MAGIC = b"L2GNNWTS"
FORMAT_VERSION = 3
_PREFIX = struct.Struct("<8sII")
_MAX_HEADER = 1 << 20
#: the largest weights file read (a FIFO, a device or a bigger file is refused: agent/files.py)
MAX_FILE_BYTES = 256 << 20
_DIGEST = 32  # bytes of the version-2 trailer
MAX_STEPS = 1024  # rounds of message passing a file may ask for
MAX_SIZE = 4096  # hidden and readout sizes a file may ask for
ENVELOPE_KEYS = ("sizes", "mean_degree", "degree", "families")

READOUTS = ("local", "global")
#: what a robot may observe locally to start h(0): a constant, its degree, ln(degree),
#: "random", a uniform [0, 1) value the robot draws from (run seed, robot id)
#: (agent/inputs.py), and "log_size", ln n of the team size n that every robot is told (its
#: team's roster, as it is told its own id: the agent's --team-size); "random" may be listed
#: k times (k independent values), the others once
FEATURES = ("one", "degree", "log_degree", "random", "log_size")
#: how a robot combines its neighbours' messages: their sum (the paper) or their mean
AGGREGATIONS = ("sum", "mean")
#: what the readout MLP outputs: lambda_2 itself (the paper) or ln(lambda_2), whose exp is
#: the estimate (never negative)
OUTPUTS = ("linear", "log")


#: what a file may hold (the header's optional ``kind``; absent: "estimator")
KINDS = ("estimator", "policy")


class WeightsError(ValueError):
    """A weights file that cannot be used; the message is one line."""


class TensorConfig(Protocol):
    """A config `write_weights` writes beside ModelConfig: its kind, header dict and tensors."""

    @property
    def kind(self) -> str: ...

    def to_dict(self) -> dict[str, Any]: ...

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]: ...


#: how a global readout pools the robots' final states (both invariant to robot order):
#: "mean": the readout MLP of the mean state; "readout_mean": the mean of the per-robot
#: readout MLP outputs (each robot's local estimate, averaged)
GLOBAL_POOLS = ("mean", "readout_mean")


@dataclass(frozen=True)
class ModelConfig:
    """What rebuilds the model: shared by the torch trainer and the numpy agent."""

    hidden_size: int = 100
    steps: int = 8
    readout: str = "local"
    readout_hidden: int = 100
    features: tuple[str, ...] = ("one", "degree")
    gate_order: str = "rzn"
    global_pool: str = "mean"
    aggregation: str = "sum"
    output: str = "linear"
    #: what the local readout reads beside h(T): nothing (the paper), or "hops", the robot's
    #: hop profile (agent/hops.py; its robots' states then carry their balls on the wire).
    #: Written to the file only when not empty, so older files keep their bytes.
    readout_inputs: tuple[str, ...] = ()
    #: a second readout MLP (tensors ``team.*``, the same shape as ``readout.*``) whose mean
    #: over the robots is the team estimate the agreement computes (a "readout_mean" global
    #: readout beside the local one); False: the agreement pools the local readouts.
    #: Written to the file only when true.
    team_readout: bool = False

    def __post_init__(self) -> None:
        for name, hi in (
            ("hidden_size", MAX_SIZE),
            ("steps", MAX_STEPS),
            ("readout_hidden", MAX_SIZE),
        ):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= hi:
                raise ValueError(f"{name} must be an int in 1..{hi}, not {value!r}")
        for name in ("readout", "gate_order", "global_pool", "aggregation", "output"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name} must be a string, not {getattr(self, name)!r}")
        if not isinstance(self.features, tuple) or not all(
            isinstance(f, str) for f in self.features
        ):
            raise ValueError(f"features must be a list of names, not {self.features!r}")
        if self.readout not in READOUTS:
            raise ValueError(f"readout must be one of {READOUTS}, not {self.readout!r}")
        if self.steps < 1 or self.hidden_size < len(self.features) or self.readout_hidden < 1:
            raise ValueError("steps, readout_hidden must be >= 1 and hidden_size >= #features")
        unknown = [f for f in self.features if f not in FEATURES]
        if unknown:
            raise ValueError(f"unknown input features {unknown}; known: {FEATURES}")
        twice = [f for f in set(self.features) if f != "random" and self.features.count(f) > 1]
        if twice:
            raise ValueError(f"input features {sorted(twice)} listed twice")
        if self.gate_order != "rzn":
            raise ValueError(f"gate_order must be 'rzn' (PyTorch GRU), not {self.gate_order!r}")
        if self.global_pool not in GLOBAL_POOLS:
            raise ValueError(f"global_pool must be one of {GLOBAL_POOLS}, not {self.global_pool!r}")
        if self.aggregation not in AGGREGATIONS:
            raise ValueError(f"aggregation must be one of {AGGREGATIONS}, not {self.aggregation!r}")
        if self.output not in OUTPUTS:
            raise ValueError(f"output must be one of {OUTPUTS}, not {self.output!r}")
        if (
            not isinstance(self.readout_inputs, tuple)
            or any(x not in READOUT_INPUTS for x in self.readout_inputs)
            or len(set(self.readout_inputs)) != len(self.readout_inputs)
        ):
            raise ValueError(
                f"readout_inputs must list distinct names of {READOUT_INPUTS}, "
                f"not {list(self.readout_inputs)!r}"
            )
        if self.readout_inputs and self.readout != "local":
            raise ValueError("readout_inputs need the local readout")
        if not isinstance(self.team_readout, bool):
            raise ValueError(f"team_readout must be true or false, not {self.team_readout!r}")
        if self.team_readout and self.readout != "local":
            raise ValueError("team_readout needs the local readout")

    @property
    def random_inputs(self) -> int:
        """How many random inputs each robot draws (agent/inputs.py)."""
        return self.features.count("random")

    def to_dict(self) -> dict[str, Any]:
        return {
            "hidden_size": self.hidden_size,
            "steps": self.steps,
            "readout": self.readout,
            "readout_hidden": self.readout_hidden,
            "features": list(self.features),
            "gate_order": self.gate_order,
            "global_pool": self.global_pool,
            "aggregation": self.aggregation,
            "output": self.output,
            **({"readout_inputs": list(self.readout_inputs)} if self.readout_inputs else {}),
            **({"team_readout": True} if self.team_readout else {}),
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ModelConfig:
        known = set(cls().to_dict()) | {"readout_inputs", "team_readout"}
        extra = set(d) - known
        if extra:
            raise ValueError(f"unknown config keys {sorted(extra)}")
        kw = dict(d)
        if "features" in kw:
            if not isinstance(kw["features"], list | tuple):
                raise ValueError(f"features must be a list of names, not {kw['features']!r}")
            kw["features"] = tuple(kw["features"])
        if "readout_inputs" in kw:
            if not isinstance(kw["readout_inputs"], list | tuple):
                raise ValueError(f"readout_inputs must be a list, not {kw['readout_inputs']!r}")
            kw["readout_inputs"] = tuple(kw["readout_inputs"])
        return cls(**kw)

    @property
    def uses_hops(self) -> bool:
        """The readout reads the hop profile (agent/hops.py)."""
        return "hops" in self.readout_inputs

    @property
    def readout_width(self) -> int:
        """Values the readout MLP reads: h(T), then the hop profile when it is listed."""
        return self.hidden_size + (hop_width(self.steps) if self.uses_hops else 0)

    def tensor_shapes(self) -> dict[str, tuple[int, ...]]:
        """Every tensor the model needs, by name, with its shape."""
        h, r = self.hidden_size, self.readout_hidden
        return {
            "message.weight": (h, h),
            "message.bias": (h,),
            "gru.weight_ih": (3 * h, h),
            "gru.weight_hh": (3 * h, h),
            "gru.bias_ih": (3 * h,),
            "gru.bias_hh": (3 * h,),
            "readout.hidden.weight": (r, self.readout_width),
            "readout.hidden.bias": (r,),
            "readout.out.weight": (1, r),
            "readout.out.bias": (1,),
            **(
                {
                    "team.hidden.weight": (r, self.readout_width),
                    "team.hidden.bias": (r,),
                    "team.out.weight": (1, r),
                    "team.out.bias": (1,),
                }
                if self.team_readout
                else {}
            ),
        }


def range_reasons(adj: np.ndarray, env: dict[str, Any] | None) -> list[str]:
    """Why a team (its adjacency matrix) has a size or degrees outside a recorded envelope
    (empty: inside)."""
    if env is None:
        return ["the weights file records no training envelope"]
    deg = np.asarray(adj).sum(axis=1)
    n = len(deg)
    reasons: list[str] = []
    lo, hi = env["sizes"]
    if not lo <= n <= hi:
        reasons.append(f"{n} robots, trained on {lo}-{hi}")
    mean = float(deg.mean())
    lo, hi = env["mean_degree"]
    if not lo <= mean <= hi:
        reasons.append(f"mean degree {mean:.2f}, trained on {lo:g}-{hi:g}")
    lo, hi = env["degree"]
    if deg.min() < lo or deg.max() > hi:
        reasons.append(f"robot degrees {int(deg.min())}-{int(deg.max())}, trained on {lo}-{hi}")
    return reasons


def outside_reasons(adj: np.ndarray, weights: Weights) -> list[str]:
    """Why a team is outside what a model was trained on (empty: inside): its size or
    degrees (`range_reasons`); its shape, when the calibration counts shapes and saw too
    few like it (agent/interval.py `Calibration.shape_reason`); or, for a model with no
    random input and no hop readout, a regular team (an anonymous message-passing network
    gives every d-regular team one answer: the 1-WL limit; the hop profile of agent/hops.py
    tells such teams apart)."""
    reasons = range_reasons(adj, weights.envelope)
    deg = np.asarray(adj).sum(axis=1)
    if weights.interval is not None:
        shape = weights.interval.shape_reason(len(deg), deg.astype(int).tolist())
        if shape is not None:
            reasons.append(shape)
    cfg = weights.config
    if len(deg) > 1 and np.all(deg == deg[0]) and not ("random" in cfg.features or cfg.uses_hops):
        reasons.append(
            f"every robot has degree {int(deg[0])} and the model has no random input, so it "
            f"gives every {int(deg[0])}-regular team the same estimate"
        )
    return reasons


def agreed_halfwidth(weights: Weights, adj: np.ndarray) -> float | None:
    """The relative half-width of the agreed estimate's error bar that ``weights``'
    calibration (agent/interval.py) gives a team of this adjacency, or None without one."""
    if weights.interval is None:
        return None
    degrees = [int(d) for d in np.asarray(adj).sum(axis=1)]
    lo, hi = weights.interval.agreed(1.0, len(degrees), degrees)
    return (hi - lo) / 2.0


def choose_auto(
    paper: Weights,
    general: Weights,
    adj: np.ndarray,
    names: tuple[str, str] = ("the paper model", "the general model"),
) -> tuple[str, str]:
    """What ``--weights auto`` runs a team of this adjacency with: ("paper" | "general",
    why). The paper model is a candidate only inside its training envelope
    (`outside_reasons`); then, when both files carry a calibration, the one whose error bar
    for a team of this size and degrees is narrower (the calibration is the measurement:
    docs/trust.md), else the paper model (the most accurate on its training family).
    ``names``: how the reason names the two (the orchestrator gives the file names)."""
    p_name, g_name = names
    outside = outside_reasons(adj, paper)
    if outside:
        return "general", f"outside {p_name}'s envelope ({'; '.join(outside)})"
    hp, hg = agreed_halfwidth(paper, adj), agreed_halfwidth(general, adj)
    inside = f"{len(adj)} robots inside {p_name}'s training envelope"
    if hp is not None and hg is not None:
        bars = (
            f"90 % error bars for a team of this size and degrees: {g_name} "
            f"+/- {100 * hg:.0f} %, {p_name} +/- {100 * hp:.0f} %"
        )
        if hg < hp:
            return "general", f"{inside}, but {g_name}'s bar is narrower ({bars})"
        return "paper", f"{inside}, and its bar is the narrower ({bars})"
    return "paper", f"{inside}: the paper model, the most accurate there (weights/README.md)"


def check_envelope(env: Any) -> dict[str, Any]:
    """An envelope as written in a header, checked (ValueError naming the problem)."""
    if not isinstance(env, dict) or set(env) != set(ENVELOPE_KEYS):
        raise ValueError(f"envelope must be an object with keys {list(ENVELOPE_KEYS)}")
    for name in ("sizes", "mean_degree", "degree"):
        pair = env[name]
        if (
            not isinstance(pair, list)
            or len(pair) != 2
            or not all(isinstance(x, int | float) and not isinstance(x, bool) for x in pair)
            or not 0 <= pair[0] <= pair[1]
        ):
            raise ValueError(f"envelope {name} must be [lo, hi] with 0 <= lo <= hi")
    fams = env["families"]
    if not isinstance(fams, list) or not all(isinstance(f, str) for f in fams):
        raise ValueError("envelope families must be a list of names")
    return dict(env)


def _checked_envelope(envelope: Mapping[str, Any]) -> dict[str, Any]:
    try:
        return check_envelope(dict(envelope))
    except ValueError as exc:
        raise WeightsError(f"cannot write: {exc}") from None


def _envelope_from_provenance(prov: Mapping[str, Any]) -> dict[str, Any] | None:
    """A version-1 file's envelope: sizes and family from its recorded training data.

    Degrees are not recorded there; for the paper's setting (rgg, radius 0.45, 9-11
    robots, the only one version-1 files were trained on) they are PAPER_DEGREES."""
    data = prov.get("train_data") if isinstance(prov, Mapping) else None
    if not isinstance(data, Mapping):
        return None
    sizes, family = data.get("sizes"), data.get("family")
    if not isinstance(sizes, list) or not sizes or not isinstance(family, str):
        return None
    env: dict[str, Any] = {"sizes": [min(sizes), max(sizes)], "families": [family]}
    if family == "rgg" and data.get("radius") == 0.45 and env["sizes"] == [9, 11]:
        env.update(PAPER_DEGREES)
    else:
        env.update({"mean_degree": [0.0, float(max(sizes) - 1)], "degree": [1, max(sizes) - 1]})
    return env


#: measured on the paper-setting training set: `python -m trainer data` (100,000 rgg
#: graphs, 9-11 robots, radius 0.45, seed 0), then GraphSet.envelope()
PAPER_DEGREES: dict[str, list[float]] = {"mean_degree": [1.7778, 9.0909], "degree": [1, 10]}


@dataclass(frozen=True)
class Weights:
    """A loaded, validated weights file."""

    config: ModelConfig
    tensors: dict[str, np.ndarray]
    provenance: dict[str, Any] = field(default_factory=dict)
    version: int = FORMAT_VERSION
    envelope_: dict[str, Any] | None = None
    #: the error-bar calibration (agent/interval.py), or None: no interval
    interval: Calibration | None = None

    @property
    def envelope(self) -> dict[str, Any] | None:
        """What the model was trained on (ENVELOPE_KEYS), or None when nobody knows."""
        if self.envelope_ is not None:
            return self.envelope_
        return _envelope_from_provenance(self.provenance)


def write_weights(
    path: str | Path,
    config: ModelConfig | TensorConfig,
    tensors: Mapping[str, np.ndarray],
    provenance: Mapping[str, Any] | None = None,
    envelope: Mapping[str, Any] | None = None,
    interval: Calibration | None = None,
) -> Path:
    """Write a weights file; the tensors must match `config.tensor_shapes()` exactly. A
    config with a ``kind`` other than "estimator" (agent/policy.py) writes that kind."""
    path = Path(path)
    shapes = config.tensor_shapes()
    if set(tensors) != set(shapes):
        raise WeightsError(f"tensors {sorted(tensors)} do not match the model's {sorted(shapes)}")
    entries, blobs, offset = [], [], 0
    for name, shape in shapes.items():
        arr = np.ascontiguousarray(np.asarray(tensors[name], dtype="<f4"))
        if arr.shape != shape:
            raise WeightsError(f"tensor {name} has shape {arr.shape}, expected {shape}")
        blob = arr.tobytes()
        entries.append({"name": name, "shape": list(shape), "offset": offset, "nbytes": len(blob)})
        blobs.append(blob)
        offset += len(blob)
    payload = b"".join(blobs)
    kind = getattr(config, "kind", "estimator")
    if kind not in KINDS:
        raise WeightsError(f"cannot write: kind {kind!r} is not one of {KINDS}")
    header = {
        **({"kind": kind} if kind != "estimator" else {}),
        "config": config.to_dict(),
        "provenance": dict(provenance or {}),
        "envelope": None if envelope is None else _checked_envelope(envelope),
        "interval": None if interval is None else interval.to_dict(),
        "tensors": entries,
        "payload_nbytes": len(payload),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
    }
    hbytes = json.dumps(header, sort_keys=True).encode("utf-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    body = _PREFIX.pack(MAGIC, FORMAT_VERSION, len(hbytes)) + hbytes + payload
    tmp.write_bytes(body + hashlib.sha256(body).digest())
    tmp.replace(path)
    return path


#: weights files loaded by `preload`, by path: (the file's identity then, the weights)
_PRELOADED: dict[str, tuple[tuple[int, int, int, int], Weights]] = {}


def _identity(path: Path) -> tuple[int, int, int, int] | None:
    try:
        st = path.stat()
    except OSError:
        return None
    return (st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns)


def preload(path: str | Path) -> None:
    """Load ``path`` now and keep it (the zygote, orchestrator/zygote.py): a robot forked
    afterwards gets these weights from `load_weights` without reading or checking the file
    again, as long as it is the same file, unchanged (device, inode, size, mtime)."""
    path = Path(path)
    ident = _identity(path)
    if ident is not None:
        _PRELOADED[str(path)] = (ident, load_weights(path))


def load_weights(path: str | Path) -> Weights:
    """Read and validate a weights file, or raise a one-line `WeightsError`."""
    path = Path(path)
    kept = _PRELOADED.get(str(path))
    if kept is not None and kept[0] == _identity(path):
        return kept[1]

    version, header, payload, fail = read_container(path, "estimator")
    config, envelope, interval = _header_records(header, version, fail)
    tensors = read_tensors(header["tensors"], config.tensor_shapes(), payload, fail)
    prov = header["provenance"] if isinstance(header["provenance"], dict) else {}
    return Weights(config, tensors, prov, version, envelope, interval)


#: how `load_weights`'s steps raise: a WeightsError naming the file and the problem
_Fail = Callable[[str], WeightsError]

_READERS = {"estimator": "agent.weights.load_weights", "policy": "agent.policy.load_policy"}


def read_container(
    path: str | Path, kind: str
) -> tuple[int, dict[str, Any], bytes, Callable[[str], WeightsError]]:
    """The checked container of a ``kind`` file (module docstring): its version, header (an
    object with the required keys, its ``kind`` checked), payload (size and checksums
    checked) and the ``fail`` that names the file; a one-line `WeightsError` otherwise."""
    path = Path(path)

    def fail(problem: str) -> WeightsError:
        return WeightsError(f"{path}: {problem}")

    try:
        data = read_regular_file(path, MAX_FILE_BYTES)
    except OSError as exc:
        raise fail(f"cannot read weights file ({exc.strerror or exc})") from None
    version, hlen, data = _checked_body(data, fail)
    header, payload = _header_and_payload(data, hlen, fail)
    found = header.get("kind", "estimator")
    if found not in KINDS:
        raise fail(f"unknown kind {found!r} (this reader knows {list(KINDS)})")
    if found != kind:
        raise fail(f"holds {found} weights, not {kind} weights: load it with {_READERS[found]}")
    return version, header, payload, fail


def _checked_body(data: bytes, fail: _Fail) -> tuple[int, int, bytes]:
    """The file's version and header length, and its bytes without the trailing checksum
    (checked: version 2 and later)."""
    if len(data) < _PREFIX.size:
        raise fail(f"truncated: {len(data)} bytes is shorter than the {_PREFIX.size}-byte prefix")
    magic, version, hlen = _PREFIX.unpack_from(data)
    if magic != MAGIC:
        raise fail(f"not a weights file (magic {magic!r}, expected {MAGIC!r})")
    if version > FORMAT_VERSION or version < 1:
        raise fail(
            f"format version {version} is not supported (this reader knows 1..{FORMAT_VERSION});"
            " upgrade the agent package"
        )
    if version >= 2:
        if len(data) < _PREFIX.size + _DIGEST:
            raise fail(f"truncated: {len(data)} bytes, too short for a version-{version} file")
        data, digest = data[:-_DIGEST], data[-_DIGEST:]
        if hashlib.sha256(data).digest() != digest:
            raise fail("corrupted or truncated: the file's checksum does not match its contents")
    return version, hlen, data


def _header_and_payload(data: bytes, hlen: int, fail: _Fail) -> tuple[dict[str, Any], bytes]:
    """The JSON header (an object with the required keys) and the payload it describes
    (size and checksum checked)."""
    if hlen > _MAX_HEADER or _PREFIX.size + hlen > len(data):
        raise fail(f"truncated or corrupt header (header length {hlen}, file {len(data)} bytes)")
    try:
        header = json.loads(data[_PREFIX.size : _PREFIX.size + hlen].decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise fail(f"corrupt header ({exc.__class__.__name__})") from None
    if not isinstance(header, dict):
        raise fail("corrupt header (not a JSON object)")
    missing = {"config", "provenance", "tensors", "payload_nbytes", "payload_sha256"} - set(header)
    if missing:
        raise fail(f"header lacks {sorted(missing)}")
    payload = data[_PREFIX.size + hlen :]
    if not is_int(header["payload_nbytes"]) or not isinstance(header["payload_sha256"], str):
        raise fail("corrupt header (payload_nbytes must be an int, payload_sha256 a string)")
    if len(payload) != header["payload_nbytes"]:
        raise fail(
            f"truncated or padded: payload is {len(payload)} bytes, header says "
            f"{header['payload_nbytes']}"
        )
    if hashlib.sha256(payload).hexdigest() != header["payload_sha256"]:
        raise fail("corrupted: payload checksum does not match the header")
    return header, payload


def _header_records(
    header: dict[str, Any], version: int, fail: _Fail
) -> tuple[ModelConfig, dict[str, Any] | None, Calibration | None]:
    """The header's model config, envelope (or None) and interval calibration (or None)."""
    try:
        config = ModelConfig.from_dict(header["config"])
    except (TypeError, ValueError) as exc:
        raise fail(f"bad model config ({exc})") from None
    envelope = header.get("envelope")
    if envelope is not None:
        try:
            envelope = check_envelope(envelope)
        except ValueError as exc:
            raise fail(f"bad envelope ({exc})") from None
    interval = None
    if version >= 3 and header.get("interval") is not None:
        try:
            interval = Calibration.from_dict(header["interval"])
        except ValueError as exc:
            raise fail(f"bad interval ({exc})") from None
    return config, envelope, interval


def read_tensors(
    entries: Any, shapes: Mapping[str, tuple[int, ...]], payload: bytes, fail: _Fail
) -> dict[str, np.ndarray]:
    """The header's tensor entries read from the payload (float64): each of ``shapes`` once,
    finite, the entries tiling the payload; ``fail``'s WeightsError otherwise."""
    if not isinstance(entries, list):
        raise fail("corrupt header (tensors must be a list)")
    tensors: dict[str, np.ndarray] = {}
    for entry in entries:
        name, arr = _tensor(entry, shapes, tensors, payload, fail)
        tensors[name] = arr
    absent = set(shapes) - set(tensors)
    if absent:
        raise fail(f"missing tensors {sorted(absent)}")
    end = 0
    for off, nbytes in sorted((e["offset"], e["nbytes"]) for e in entries):
        if off != end:
            raise fail("tensors do not tile the payload (two share bytes, or a gap)")
        end = off + nbytes
    if end != len(payload):
        raise fail("tensors do not tile the payload (bytes left over)")
    return tensors


def _tensor(
    entry: Any,
    shapes: Mapping[str, tuple[int, ...]],
    seen: Container[str],
    payload: bytes,
    fail: _Fail,
) -> tuple[str, np.ndarray]:
    """One tensor entry's name (none of ``seen``) and values (float64), its shape and bytes
    checked."""
    if not isinstance(entry, dict):
        raise fail("corrupt header (a tensor entry is not an object)")
    name = entry.get("name")
    if not isinstance(name, str) or name not in shapes:
        raise fail(f"unexpected tensor {name!r}")
    if name in seen:
        raise fail(f"tensor {name} is listed twice")
    raw_shape = entry.get("shape")
    if not isinstance(raw_shape, list) or not all(is_int(x) for x in raw_shape):
        raise fail(f"tensor {name} has a malformed shape {raw_shape!r}")
    shape = tuple(raw_shape)
    if shape != shapes[name]:
        raise fail(f"tensor {name} has shape {shape}, config needs {shapes[name]}")
    off, nbytes = entry.get("offset"), entry.get("nbytes")
    if not isinstance(off, int) or not isinstance(nbytes, int) or not is_int(off + nbytes):
        raise fail(f"tensor {name} has a non-integer offset or size")
    if nbytes != 4 * int(np.prod(shape)) or off < 0 or off + nbytes > len(payload):
        raise fail(f"tensor {name} has a bad offset/size")
    arr = np.frombuffer(payload, dtype="<f4", count=nbytes // 4, offset=off).reshape(shape)
    if not np.all(np.isfinite(arr)):
        raise fail(f"tensor {name} holds NaN or inf")
    return name, arr.astype(np.float64)
