"""Enter a named network namespace from Python (3.11 has no ``os.setns``): ctypes ``setns``.

Used by a forked robot (orchestrator/zygote.py) before it opens its session, and by the
link relay (orchestrator/netns/relay.py) to make a tap device in each end's namespace.
"""

from __future__ import annotations

import ctypes
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

NETNS_DIR = Path("/run/netns")  # where ``ip netns add`` keeps its names
CLONE_NEWNET = 0x40000000


def enter(name: str) -> None:
    """Move the calling thread into namespace ``name`` (a forked robot, before its session)."""
    fd = os.open(NETNS_DIR / name, os.O_RDONLY)
    try:
        enter_fd(fd)
    finally:
        os.close(fd)


def enter_fd(fd: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    if libc.setns(fd, CLONE_NEWNET) != 0:
        raise OSError(ctypes.get_errno(), "setns")


@contextmanager
def inside(name: str) -> Iterator[None]:
    """Run the block in namespace ``name``, then come back (the calling thread only)."""
    home = os.open("/proc/thread-self/ns/net", os.O_RDONLY)
    try:
        enter(name)
        yield
    finally:
        enter_fd(home)
        os.close(home)
