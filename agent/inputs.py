"""Every random choice of a run, as a hash of (run seed, names): repeatable, order-free.

``uniform(seed, *parts)`` is SHA-256 of the UTF-8 of ``":".join([tag, str(seed), *parts])``,
its first 8 bytes read as an unsigned little-endian integer, divided by 2**64: a value in
[0, 1) that depends on nothing else (not on the order messages arrive in), so the same
seed gives the same run. The tags in use:

* ``l2gnn-random-input:<seed>:<robot>:<i>``: the robot's i-th random input (below);
* ``l2gnn-drop:<seed>:<receiver>:<sender>:<round>``: the coin of a --drop fault
  (the state is dropped when the value is below p);
* ``l2gnn-jitter:<seed>:<robot>:<round>``: the delay jitter, -J + 2 J u ms.

A robot's random inputs: a model with the "random" input feature k times (agent/weights.py
FEATURES) starts each robot's h(0) with k values only that robot draws, which breaks the
symmetry an anonymous message-passing network cannot (every d-regular team would otherwise
get one answer). The values are hashes, so a run with the same seed repeats bit for bit and
anyone (the orchestrator, a test, the batch model) can recompute every robot's values::

    digest = SHA-256(UTF-8 of "l2gnn-random-input:<seed>:<robot id>:<i>")   i = 0 .. k-1
    u_i    = (first 8 bytes of digest, read as an unsigned little-endian integer) / 2**64

``seed`` and ``i`` are written in decimal (``str(int)``), the id exactly as in the topology
file.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

import numpy as np

PREFIX = "l2gnn-random-input"


def uniform(tag: str, seed: int, *parts: object) -> float:
    """The value in [0, 1) of (tag, seed, parts); see the module docstring."""
    text = ":".join([tag, str(int(seed)), *(str(p) for p in parts)])
    digest = hashlib.sha256(text.encode("utf-8")).digest()
    return int.from_bytes(digest[:8], "little") / 2.0**64


def random_input(seed: int, robot: str, count: int = 1) -> np.ndarray:
    """Robot ``robot``'s ``count`` uniform [0, 1) inputs for a run with seed ``seed``."""
    return np.array([uniform(PREFIX, seed, robot, i) for i in range(count)], dtype=np.float64)


def random_inputs(seed: int, robots: Iterable[str], count: int = 1) -> np.ndarray:
    """The inputs [n, count] of several robots, in the order given (for the batch model)."""
    rows = [random_input(seed, r, count) for r in robots]
    return np.stack(rows) if rows else np.zeros((0, count))
