"""What a radio link is, numpy only: a pair of robots closer than the range, optionally lossy.

The link rule is the unit disk of agent/graphs.py ``geometric_links``: robots i and j are
linked where their distance is below the range R (strictly). A team may add a loss curve
(`LossCurve`, the ``loss`` of a topology file, docs/topology.md): a state sent over a link
of length d < R is dropped with probability

    p(d) = max * s(x),   x = clip((d / R - start) / (1 - start), 0, 1),   s(x) = 3 x^2 - 2 x^3

no loss up to ``start`` x R, then rising smoothly (zero slope at both ends: the cubic
smoothstep, Hermite interpolation of 0 and 1) to ``max`` at the range, beyond which there is
no link. With ``max`` = 1 a link's delivery probability 1 - p(d) falls smoothly to zero at
the range: the shape of the link weights Sabattini, Secchi, Chopra and Fantuzzi use for
connectivity control on moving robots (IEEE T-RO 29(5), 2013), so the same curve can weight
links later. ``smoothstep`` is the one model; ``start`` defaults to 0.5 and ``max`` to 1.

**Link weights** (`link_weight`, `link_weight_slope`: robots that act, agent/control.py): the
weight of a link of length d under range R is the delivery probability of that curve with
``max`` = 1,

    w(d) = 1 - s(x)   for d < R,   0 for d >= R,

1 up to ``start`` x R, falling smoothly to 0 at R (w'(d) = -6 x (1 - x) / ((1 - start) R),
0 at both ends of the fall). The weighted Laplacian has L_ij = -w(d_ij) off the diagonal and
the row sums on it; a team is connected under the weights exactly when it is under the unit
disk (every link has w > 0). ``start`` is ``WEIGHT_START`` = 0.5 unless given.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

MODELS = ("smoothstep",)
#: where a link's weight begins to fall, as a fraction of the range (module docstring)
WEIGHT_START = 0.5
_KEYS = ("model", "start", "max")


@dataclass(frozen=True)
class LossCurve:
    """Drop probability as a function of link length over the range (module docstring)."""

    model: str = "smoothstep"
    start: float = 0.5  # the fraction of the range where loss begins, in [0, 1)
    max: float = 1.0  # the drop probability at the range, in (0, 1]

    def __post_init__(self) -> None:
        if self.model not in MODELS:
            raise ValueError(f"loss model {self.model!r} is not known (one of {MODELS})")
        if not _number(self.start) or not 0.0 <= self.start < 1.0:
            raise ValueError(f"loss 'start' must be a number in [0, 1), not {self.start!r}")
        if not _number(self.max) or not 0.0 < self.max <= 1.0:
            raise ValueError(f"loss 'max' must be a number in (0, 1], not {self.max!r}")

    def drop(self, distance: np.ndarray | float, radius: float) -> np.ndarray:
        """The drop probability of links of length ``distance`` under range ``radius``:
        `p(d)` below the range, 1 (no link) at and beyond it."""
        d = np.asarray(distance, dtype=np.float64) / radius
        x = np.clip((d - self.start) / (1.0 - self.start), 0.0, 1.0)
        return np.where(d < 1.0, self.max * x * x * (3.0 - 2.0 * x), 1.0)

    def to_dict(self) -> dict[str, Any]:
        """The topology file's ``loss`` object."""
        return {"model": self.model, "start": self.start, "max": self.max}

    @classmethod
    def from_dict(cls, data: Any) -> LossCurve:
        """A curve from a topology file's ``loss`` object; ValueError (one line) otherwise."""
        if not isinstance(data, dict):
            raise ValueError(f"'loss' must be an object such as {cls().to_dict()}")
        unknown = sorted(set(data) - set(_KEYS))
        if unknown:
            raise ValueError(f"'loss' has unknown key(s) {unknown}; allowed: {list(_KEYS)}")
        if "model" not in data:
            raise ValueError(f"'loss' needs a 'model' (one of {MODELS})")
        kw = {k: data[k] for k in ("start", "max") if k in data}
        return cls(model=data["model"], **{k: _float(v, k) for k, v in kw.items()})


def _number(value: Any) -> bool:
    return not isinstance(value, bool) and isinstance(value, (int, float)) and math.isfinite(value)


def _float(value: Any, key: str) -> Any:
    """A number as a float; anything else as given (so __post_init__ names it)."""
    return float(value) if _number(value) else value


def link_lengths(pos: np.ndarray) -> np.ndarray:
    """Pairwise distances [..., n, n] of robots at ``pos`` [..., n, d]."""
    p = np.asarray(pos, dtype=np.float64)
    return np.sqrt(((p[..., :, None, :] - p[..., None, :, :]) ** 2).sum(-1))


def _fall(distance: np.ndarray | float, radius: float, start: float) -> np.ndarray:
    return np.clip((np.asarray(distance, dtype=np.float64) / radius - start) / (1.0 - start), 0, 1)


def link_weight(
    distance: np.ndarray | float, radius: float, start: float = WEIGHT_START
) -> np.ndarray:
    """w(d): 1 up to ``start`` x R, smoothstep down to 0 at R, 0 beyond (module docstring)."""
    x = _fall(distance, radius, start)
    inside = np.asarray(distance, dtype=np.float64) < radius
    return np.where(inside, 1.0 - x * x * (3.0 - 2.0 * x), 0.0)


def link_weight_slope(
    distance: np.ndarray | float, radius: float, start: float = WEIGHT_START
) -> np.ndarray:
    """dw/dd (<= 0): 0 up to ``start`` x R and from R on, -6 x (1 - x) / ((1 - start) R) between."""
    x = _fall(distance, radius, start)
    inside = np.asarray(distance, dtype=np.float64) < radius
    return np.where(inside, -6.0 * x * (1.0 - x) / ((1.0 - start) * radius), 0.0)
