"""Error bars from what the robots know: calibrated residual quantiles, by bucket.

A weights file may carry a calibration (the header's ``interval``, weights format version
3; `python -m trainer calibrate` makes it). It holds, for a level L (0.9: meant to hold the
true lambda_2 90 % of the time), the (1 - L) / 2 and (1 + L) / 2 split-conformal quantiles
of the residual ``ln lambda_2 - ln estimate`` measured on calibration graphs, per bucket of
what every robot knows after the agreement, without the truth (`features`):

* n, the team size (``size_edges``);
* the team's degree spread: the standard deviation of the robots' degrees over their mean
  (``cv_edges``), from the degrees the agreement gathers with the readouts;
* the share of robots of degree 1 or 2 (``low_edges``): chains, rings, trees, stars.

The agreed estimate's interval is looked up by (n, spread, share); every robot that holds the
same degrees gets the same one. A robot's own estimate's interval also by whether its hop ball
after T rounds was short of the team (``wide``: only a model that reads hop profiles knows;
for the others it is false, in calibration too). Without an agreement a robot knows no
other degrees, and gives no interval.

The interval is [estimate * exp(lo), estimate * exp(hi)]. It is valid for graphs like the
calibration set (its ``calibrated_on`` says which); on other families the coverage is what
docs/trust.md measures. Header form::

    "interval": {"level": 0.9, "size_edges": [8, 16, 32, 64], "cv_edges": [a, b, c],
                 "low_edges": [0.1, 0.5],
                 "agreed_lo": [[[...]]], "agreed_hi": [[[...]]],  # [size][cv][low]
                 "local_lo": [[[[lo, lo_wide]]]], "local_hi": [[[[...]]]],  # [size][cv][low][wide]
                 "calibrated_on": {...}}

Bin k of a feature holds the values x with edges[k-1] <= x < edges[k].

An optional ``shape`` (absent in files calibrated before it: no shape check) counts the
calibration graphs per cell of (team size by ``size_edges``, cycle rank per robot, leaf
share)::

    "shape": {"cycle_edges": [...], "leaf_edges": [...], "counts": [[[int]]],  # [size][cycle][leaf]
              "min_count": 3}

The cycle rank per robot is (links - n + 1) / n (0 for a tree), the leaf share the share of
robots of degree 1; both come from the degrees the agreement gathers (links = the sum of the
degrees / 2). A team whose cell holds fewer than ``min_count`` calibration graphs has a shape
the calibration never saw (`Calibration.shape_reason`): its error bar is not calibrated for
it, and it is outside the model's envelope (agent/weights.py `outside_reasons`).
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

TINY = 1e-6  # estimates are clamped here before their log (a linear model may give <= 0)
KEYS = (
    "level", "size_edges", "cv_edges", "low_edges", "agreed_lo", "agreed_hi", "local_lo",
    "local_hi", "calibrated_on",
)  # fmt: skip


def features(degrees: Iterable[int]) -> tuple[float, float]:
    """(degree spread: std / mean, share of robots of degree 1 or 2) of a team's degrees."""
    d = [float(x) for x in degrees]
    if not d:
        return 0.0, 0.0
    mean = math.fsum(d) / len(d)
    var = math.fsum((x - mean) ** 2 for x in d) / len(d)
    cv = math.sqrt(var) / mean if mean > 0 else 0.0
    return cv, sum(1 for x in d if x <= 2) / len(d)


def shape_features(degrees: Iterable[int]) -> tuple[float, float]:
    """(cycle rank per robot, leaf share) of a team's degrees (module docstring)."""
    d = [int(x) for x in degrees]
    if not d:
        return 0.0, 0.0
    n = len(d)
    return (sum(d) / 2 - n + 1) / n, sum(1 for x in d if x == 1) / n


def _num(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _edges(raw: Any, name: str) -> tuple[float, ...]:
    if not isinstance(raw, list) or not all(_num(x) for x in raw):
        raise ValueError(f"interval {name} must be a list of numbers")
    if any(b <= a for a, b in zip(raw, raw[1:], strict=False)):
        raise ValueError(f"interval {name} must increase")
    return tuple(float(x) for x in raw)


def _table(raw: Any, shape: tuple[int, ...], name: str) -> Any:
    """A nested list of numbers of exactly ``shape``, as nested tuples."""
    if not shape:
        if not _num(raw):
            raise ValueError(f"interval {name} holds a non-number")
        return float(raw)
    if not isinstance(raw, list) or len(raw) != shape[0]:
        raise ValueError(f"interval {name} must be nested lists of shape {list(shape)}")
    return tuple(_table(r, shape[1:], name) for r in raw)


def _flat(t: Any) -> list[float]:
    return [t] if isinstance(t, float) else [x for r in t for x in _flat(r)]


def _lists(t: Any) -> Any:
    return t if isinstance(t, float) else [_lists(r) for r in t]


SHAPE_KEYS = ("cycle_edges", "leaf_edges", "counts", "min_count")


@dataclass(frozen=True)
class Shapes:
    """A calibration's ``shape`` (module docstring), validated."""

    cycle_edges: tuple[float, ...]
    leaf_edges: tuple[float, ...]
    counts: Any  # nested tuples of ints, [size][cycle][leaf]
    min_count: int

    @classmethod
    def from_dict(cls, raw: Any, sizes: int) -> Shapes:
        if not isinstance(raw, dict) or set(raw) != set(SHAPE_KEYS):
            raise ValueError(f"interval shape must be an object with keys {list(SHAPE_KEYS)}")
        cyc = _edges(raw["cycle_edges"], "cycle_edges")
        leaf = _edges(raw["leaf_edges"], "leaf_edges")
        counts = _table(raw["counts"], (sizes, len(cyc) + 1, len(leaf) + 1), "shape counts")
        if any(c < 0 or c != int(c) for c in _flat(counts)):
            raise ValueError("interval shape counts must be whole numbers >= 0")
        m = raw["min_count"]
        if not isinstance(m, int) or isinstance(m, bool) or m < 1:
            raise ValueError("interval shape min_count must be an integer >= 1")
        return cls(cyc, leaf, counts, m)

    def to_dict(self) -> dict[str, Any]:
        return {
            "cycle_edges": list(self.cycle_edges),
            "leaf_edges": list(self.leaf_edges),
            "counts": [[[int(c) for c in row] for row in size] for size in self.counts],
            "min_count": self.min_count,
        }


@dataclass(frozen=True)
class Calibration:
    """A weights file's ``interval`` (module docstring), validated."""

    level: float
    size_edges: tuple[float, ...]
    cv_edges: tuple[float, ...]
    low_edges: tuple[float, ...]
    agreed_lo: Any
    agreed_hi: Any
    local_lo: Any
    local_hi: Any
    calibrated_on: Mapping[str, Any] = field(default_factory=dict)
    shape: Shapes | None = None

    @classmethod
    def from_dict(cls, raw: Any) -> Calibration:
        """Check a header's ``interval``; ValueError naming the problem."""
        if not isinstance(raw, dict) or set(raw) - {"shape"} != set(KEYS):
            raise ValueError(f"interval must be an object with keys {list(KEYS)} (and shape)")
        level = raw["level"]
        if not _num(level) or not 0.0 < level < 1.0:
            raise ValueError("interval level must be a number in (0, 1)")
        edges = {k: _edges(raw[k], k) for k in ("size_edges", "cv_edges", "low_edges")}
        shape = tuple(len(edges[k]) + 1 for k in ("size_edges", "cv_edges", "low_edges"))
        tables = {
            name: _table(raw[name], shape if name.startswith("agreed") else (*shape, 2), name)
            for name in ("agreed_lo", "agreed_hi", "local_lo", "local_hi")
        }
        for lo, hi in (("agreed_lo", "agreed_hi"), ("local_lo", "local_hi")):
            if any(a > b for a, b in zip(_flat(tables[lo]), _flat(tables[hi]), strict=True)):
                raise ValueError(f"interval {lo} above {hi}")
        if not isinstance(raw["calibrated_on"], dict):
            raise ValueError("interval calibrated_on must be an object")
        cells = raw.get("shape")
        shapes = None if cells is None else Shapes.from_dict(cells, len(edges["size_edges"]) + 1)
        return cls(float(level), **edges, **tables, calibrated_on=dict(raw["calibrated_on"]),
                   shape=shapes)  # fmt: skip

    def to_dict(self) -> dict[str, Any]:
        return {
            "level": self.level,
            "size_edges": list(self.size_edges),
            "cv_edges": list(self.cv_edges),
            "low_edges": list(self.low_edges),
            "agreed_lo": _lists(self.agreed_lo),
            "agreed_hi": _lists(self.agreed_hi),
            "local_lo": _lists(self.local_lo),
            "local_hi": _lists(self.local_hi),
            "calibrated_on": dict(self.calibrated_on),
            **({} if self.shape is None else {"shape": self.shape.to_dict()}),
        }

    def bins(self, n: int, degrees: Iterable[int]) -> tuple[int, int, int]:
        """The (size, spread, share) bucket of a team of n with these degrees."""
        cv, low = features(degrees)
        return (
            bisect.bisect_right(self.size_edges, n),
            bisect.bisect_right(self.cv_edges, cv),
            bisect.bisect_right(self.low_edges, low),
        )

    def shape_reason(self, n: int, degrees: Iterable[int]) -> str | None:
        """Why a team of n with these degrees has a shape the calibration never saw, or None
        (inside; no ``shape`` in the file; or no calibration graph of its size at all, which
        the envelope's size check reports)."""
        if self.shape is None:
            return None
        deg = list(degrees)
        cyc, leaf = shape_features(deg)
        i = bisect.bisect_right(self.size_edges, n)
        j = bisect.bisect_right(self.shape.cycle_edges, cyc)
        k = bisect.bisect_right(self.shape.leaf_edges, leaf)
        alike = int(self.shape.counts[i][j][k])
        total = sum(int(c) for row in self.shape.counts[i] for c in row)
        if alike >= self.shape.min_count or not total:
            return None  # no calibration graph of its size at all: the size check's to say
        edges = self.size_edges
        size = (
            f"under {edges[0]:g}" if i == 0 else f"{edges[i - 1]:g} or more"
            if i == len(edges) else f"{edges[i - 1]:g}-{edges[i] - 1:g}"
        )  # fmt: skip
        return (
            f"its shape ({sum(deg) // 2} links: cycle rank {cyc:.2f} per robot, "
            f"{100 * leaf:.0f} % leaves) is like {alike} of the {total} calibration graphs of "
            f"{size} robots: its error bar is not calibrated for it"
        )

    def agreed(self, estimate: float, n: int, degrees: Iterable[int]) -> tuple[float, float]:
        """The agreed estimate's interval for a team of n robots of these degrees."""
        i, j, k = self.bins(n, degrees)
        e = max(float(estimate), TINY)
        return e * math.exp(self.agreed_lo[i][j][k]), e * math.exp(self.agreed_hi[i][j][k])

    def local(
        self, estimate: float, n: int, degrees: Iterable[int], wide: bool
    ) -> tuple[float, float]:
        """A robot's own estimate's interval (``wide``: its ball after T rounds is short)."""
        i, j, k = self.bins(n, degrees)
        e, w = max(float(estimate), TINY), int(wide)
        return e * math.exp(self.local_lo[i][j][k][w]), e * math.exp(self.local_hi[i][j][k][w])


def relative_width(interval: tuple[float, float], estimate: float) -> float:
    """(hi - lo) / (2 * estimate): the interval's half-width relative to the estimate."""
    return (interval[1] - interval[0]) / (2.0 * max(float(estimate), TINY))
