"""The exported weights file: one writer, one validating reader, no torch needed.

Byte layout (all integers little-endian)::

    offset  size  field
    0       8     magic  b"L2GNNWTS"
    8       4     u32 format version (this module reads versions 1..FORMAT_VERSION)
    12      4     u32 header length H
    16      H     header: UTF-8 JSON object
    16+H    P     payload: the tensors, float32 little-endian, C order, back to back

The header holds::

    {"config": {...model config, see REQUIRED_CONFIG...},
     "provenance": {...free-form: data generator, epochs, validation error...},
     "tensors": [{"name": str, "shape": [int, ...], "offset": int, "nbytes": int}, ...],
     "payload_nbytes": int,
     "payload_sha256": str}

`write_weights` is the only writer and `load_weights` the only reader. The reader
checks magic, version, lengths, the checksum, every tensor's name and shape
against the config, and finiteness; any failure raises `WeightsError` whose
message is one line naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import json
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

MAGIC = b"L2GNNWTS"
FORMAT_VERSION = 1
_PREFIX = struct.Struct("<8sII")
_MAX_HEADER = 1 << 20

READOUTS = ("local", "global")
FEATURES = ("one", "degree")


class WeightsError(ValueError):
    """A weights file that cannot be used; the message is one line."""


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
    features: tuple[str, ...] = FEATURES
    gate_order: str = "rzn"
    global_pool: str = "mean"

    def __post_init__(self) -> None:
        if self.readout not in READOUTS:
            raise ValueError(f"readout must be one of {READOUTS}, not {self.readout!r}")
        if self.steps < 1 or self.hidden_size < len(self.features) or self.readout_hidden < 1:
            raise ValueError("steps, readout_hidden must be >= 1 and hidden_size >= #features")
        unknown = [f for f in self.features if f not in FEATURES]
        if unknown:
            raise ValueError(f"unknown input features {unknown}; known: {FEATURES}")
        if self.gate_order != "rzn":
            raise ValueError(f"gate_order must be 'rzn' (PyTorch GRU), not {self.gate_order!r}")
        if self.global_pool not in GLOBAL_POOLS:
            raise ValueError(f"global_pool must be one of {GLOBAL_POOLS}, not {self.global_pool!r}")

    def to_dict(self) -> dict[str, Any]:
        return {
            "hidden_size": self.hidden_size,
            "steps": self.steps,
            "readout": self.readout,
            "readout_hidden": self.readout_hidden,
            "features": list(self.features),
            "gate_order": self.gate_order,
            "global_pool": self.global_pool,
        }

    @classmethod
    def from_dict(cls, d: Mapping[str, Any]) -> ModelConfig:
        known = set(cls().to_dict())
        extra = set(d) - known
        if extra:
            raise ValueError(f"unknown config keys {sorted(extra)}")
        kw = dict(d)
        if "features" in kw:
            kw["features"] = tuple(kw["features"])
        return cls(**kw)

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
            "readout.hidden.weight": (r, h),
            "readout.hidden.bias": (r,),
            "readout.out.weight": (1, r),
            "readout.out.bias": (1,),
        }


@dataclass(frozen=True)
class Weights:
    """A loaded, validated weights file."""

    config: ModelConfig
    tensors: dict[str, np.ndarray]
    provenance: dict[str, Any] = field(default_factory=dict)
    version: int = FORMAT_VERSION


def write_weights(
    path: str | Path,
    config: ModelConfig,
    tensors: Mapping[str, np.ndarray],
    provenance: Mapping[str, Any] | None = None,
) -> Path:
    """Write a weights file; the tensors must match `config.tensor_shapes()` exactly."""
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
    header = {
        "config": config.to_dict(),
        "provenance": dict(provenance or {}),
        "tensors": entries,
        "payload_nbytes": len(payload),
        "payload_sha256": hashlib.sha256(payload).hexdigest(),
    }
    hbytes = json.dumps(header, sort_keys=True).encode("utf-8")
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_bytes(_PREFIX.pack(MAGIC, FORMAT_VERSION, len(hbytes)) + hbytes + payload)
    tmp.replace(path)
    return path


def load_weights(path: str | Path) -> Weights:
    """Read and validate a weights file, or raise a one-line `WeightsError`."""
    path = Path(path)

    def fail(problem: str) -> WeightsError:
        return WeightsError(f"{path}: {problem}")

    try:
        data = path.read_bytes()
    except OSError as exc:
        raise fail(f"cannot read weights file ({exc.strerror or exc})") from None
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
    if len(payload) != header["payload_nbytes"]:
        raise fail(
            f"truncated or padded: payload is {len(payload)} bytes, header says "
            f"{header['payload_nbytes']}"
        )
    if hashlib.sha256(payload).hexdigest() != header["payload_sha256"]:
        raise fail("corrupted: payload checksum does not match the header")
    try:
        config = ModelConfig.from_dict(header["config"])
    except (TypeError, ValueError) as exc:
        raise fail(f"bad model config ({exc})") from None
    shapes = config.tensor_shapes()
    tensors: dict[str, np.ndarray] = {}
    for entry in header["tensors"]:
        name = entry.get("name")
        if name not in shapes:
            raise fail(f"unexpected tensor {name!r}")
        shape = tuple(entry.get("shape", ()))
        if shape != shapes[name]:
            raise fail(f"tensor {name} has shape {shape}, config needs {shapes[name]}")
        off, nbytes = int(entry["offset"]), int(entry["nbytes"])
        if nbytes != 4 * int(np.prod(shape)) or off < 0 or off + nbytes > len(payload):
            raise fail(f"tensor {name} has a bad offset/size")
        arr = np.frombuffer(payload, dtype="<f4", count=nbytes // 4, offset=off).reshape(shape)
        if not np.all(np.isfinite(arr)):
            raise fail(f"tensor {name} holds NaN or inf")
        tensors[name] = arr.astype(np.float64)
    absent = set(shapes) - set(tensors)
    if absent:
        raise fail(f"missing tensors {sorted(absent)}")
    prov = header["provenance"] if isinstance(header["provenance"], dict) else {}
    return Weights(config=config, tensors=tensors, provenance=prov, version=version)
