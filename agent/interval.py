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

    @classmethod
    def from_dict(cls, raw: Any) -> Calibration:
        """Check a header's ``interval``; ValueError naming the problem."""
        if not isinstance(raw, dict) or set(raw) != set(KEYS):
            raise ValueError(f"interval must be an object with keys {list(KEYS)}")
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
        return cls(float(level), **edges, **tables, calibrated_on=dict(raw["calibrated_on"]))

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
        }

    def bins(self, n: int, degrees: Iterable[int]) -> tuple[int, int, int]:
        """The (size, spread, share) bucket of a team of n with these degrees."""
        cv, low = features(degrees)
        return (
            bisect.bisect_right(self.size_edges, n),
            bisect.bisect_right(self.cv_edges, cv),
            bisect.bisect_right(self.low_edges, low),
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
