"""Error bars from what the robots know: calibrated residual quantiles, by bucket.

A weights file may carry a calibration (the header's ``interval``, weights format version
3; `python -m trainer calibrate` makes it). It holds, for a level L (0.9: meant to hold the
true lambda_2 90 % of the time), the (1 - L) / 2 and (1 + L) / 2 split-conformal quantiles
of the residual ``ln lambda_2 - ln estimate`` measured on calibration graphs, per bucket of
features every robot knows without the truth:

* the **agreed** estimate's interval, by team size n (``size_edges``) and the *spread* of the
  robots' readouts the agreement gathered: the standard deviation over robots of
  ln(to_estimate(readout)) (`spread`; every robot holds the same readouts after a fault-free
  agreement, so every robot gets the same interval);
* each robot's **local** estimate's interval, by n and whether the robot's hop ball after T
  rounds was short of the team (``wide``: only a model that reads hop profiles knows; for
  the others it is always false, in calibration too).

The interval is [estimate * exp(lo), estimate * exp(hi)]. It is valid for graphs like the
calibration set (its ``calibrated_on`` says which); on other families the coverage is what
docs/trust.md measures. Header form::

    "interval": {"level": 0.9, "size_edges": [10, 20, 50], "spread_edges": [a, b],
                 "agreed_lo": [[...], ...], "agreed_hi": [[...], ...],   # [size bin][spread bin]
                 "local_lo": [[lo, lo_wide], ...], "local_hi": [[hi, hi_wide], ...],
                 "calibrated_on": {...}}

A size bin k holds n with size_edges[k-1] <= n < size_edges[k]; a spread bin likewise.
"""

from __future__ import annotations

import bisect
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

TINY = 1e-6  # estimates are clamped here before their log (a linear model may give <= 0)
KEYS = (
    "level", "size_edges", "spread_edges", "agreed_lo", "agreed_hi", "local_lo", "local_hi",
    "calibrated_on",
)  # fmt: skip


def spread(estimates: Iterable[float]) -> float:
    """The standard deviation of ln(max(e, TINY)) over the given estimates (0 for one)."""
    logs = [math.log(max(float(e), TINY)) for e in estimates]
    if len(logs) < 2:
        return 0.0
    mean = math.fsum(logs) / len(logs)
    return math.sqrt(math.fsum((x - mean) ** 2 for x in logs) / len(logs))


def _edges(raw: Any, name: str) -> tuple[float, ...]:
    if not isinstance(raw, list) or not all(_num(x) for x in raw):
        raise ValueError(f"interval {name} must be a list of numbers")
    if any(b <= a for a, b in zip(raw, raw[1:], strict=False)):
        raise ValueError(f"interval {name} must increase")
    return tuple(float(x) for x in raw)


def _num(x: object) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


def _table(raw: Any, rows: int, cols: int, name: str) -> tuple[tuple[float, ...], ...]:
    if (
        not isinstance(raw, list)
        or len(raw) != rows
        or not all(isinstance(r, list) and len(r) == cols and all(map(_num, r)) for r in raw)
    ):
        raise ValueError(f"interval {name} must be {rows} rows of {cols} numbers")
    return tuple(tuple(float(x) for x in r) for r in raw)


@dataclass(frozen=True)
class Calibration:
    """A weights file's ``interval`` (module docstring), validated."""

    level: float
    size_edges: tuple[float, ...]
    spread_edges: tuple[float, ...]
    agreed_lo: tuple[tuple[float, ...], ...]
    agreed_hi: tuple[tuple[float, ...], ...]
    local_lo: tuple[tuple[float, ...], ...]
    local_hi: tuple[tuple[float, ...], ...]
    calibrated_on: Mapping[str, Any] = field(default_factory=dict)

    @classmethod
    def from_dict(cls, raw: Any) -> Calibration:
        """Check a header's ``interval``; ValueError naming the problem."""
        if not isinstance(raw, dict) or set(raw) != set(KEYS):
            raise ValueError(f"interval must be an object with keys {list(KEYS)}")
        level = raw["level"]
        if not _num(level) or not 0.0 < level < 1.0:
            raise ValueError("interval level must be a number in (0, 1)")
        sizes = _edges(raw["size_edges"], "size_edges")
        spreads = _edges(raw["spread_edges"], "spread_edges")
        rows, cols = len(sizes) + 1, len(spreads) + 1
        tables = {
            name: _table(raw[name], rows, cols if name.startswith("agreed") else 2, name)
            for name in ("agreed_lo", "agreed_hi", "local_lo", "local_hi")
        }
        for lo, hi in (("agreed_lo", "agreed_hi"), ("local_lo", "local_hi")):
            for a, b in zip(tables[lo], tables[hi], strict=True):
                if any(x > y for x, y in zip(a, b, strict=True)):
                    raise ValueError(f"interval {lo} above {hi}")
        if not isinstance(raw["calibrated_on"], dict):
            raise ValueError("interval calibrated_on must be an object")
        return cls(float(level), sizes, spreads, **tables, calibrated_on=dict(raw["calibrated_on"]))

    def to_dict(self) -> dict[str, Any]:
        return {
            "level": self.level,
            "size_edges": list(self.size_edges),
            "spread_edges": list(self.spread_edges),
            "agreed_lo": [list(r) for r in self.agreed_lo],
            "agreed_hi": [list(r) for r in self.agreed_hi],
            "local_lo": [list(r) for r in self.local_lo],
            "local_hi": [list(r) for r in self.local_hi],
            "calibrated_on": dict(self.calibrated_on),
        }

    def size_bin(self, n: int) -> int:
        return bisect.bisect_right(self.size_edges, n)

    def spread_bin(self, s: float) -> int:
        return bisect.bisect_right(self.spread_edges, s)

    def agreed(self, estimate: float, n: int, spread_: float) -> tuple[float, float]:
        """The agreed estimate's interval for a team of n whose readouts spread so."""
        i, j = self.size_bin(n), self.spread_bin(spread_)
        e = max(float(estimate), TINY)
        return e * math.exp(self.agreed_lo[i][j]), e * math.exp(self.agreed_hi[i][j])

    def local(self, estimate: float, n: int, wide: bool) -> tuple[float, float]:
        """A robot's own estimate's interval (``wide``: its ball after T rounds is short)."""
        i = self.size_bin(n)
        e = max(float(estimate), TINY)
        return e * math.exp(self.local_lo[i][int(wide)]), e * math.exp(self.local_hi[i][int(wide)])


def relative_width(interval: tuple[float, float], estimate: float) -> float:
    """(hi - lo) / (2 * estimate): the interval's half-width relative to the estimate."""
    return (interval[1] - interval[0]) / (2.0 * max(float(estimate), TINY))
