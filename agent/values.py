"""Checks of decoded values shared by the validating readers (agent/wire.py, agent/weights.py)."""

from __future__ import annotations


def is_int(x: object) -> bool:
    """True for an int that is not a bool (JSON and msgpack decode true as a bool, an int)."""
    return isinstance(x, int) and not isinstance(x, bool)
