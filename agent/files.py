"""Reading an input file safely: a regular file only, bounded in size, JSON bounded in depth.

``read_regular_file(path, max_bytes)`` opens without blocking (a FIFO would wait forever for
a writer), refuses anything but a regular file (a FIFO, a device such as /dev/zero, a
directory) and more than ``max_bytes`` bytes, and raises `FileError` (an OSError whose
``strerror`` is the one-line reason) for each. ``read_json_file`` adds the JSON checks every
input file shares: UTF-8 (a byte-order mark skipped), at most ``max_depth`` levels of nesting
(deeper input would exhaust Python's stack), integers Python can read (at most 4,300 digits)
and strings that are valid Unicode (no lone surrogate such as ``"\\ud800"``); a problem there
is a ``json.JSONDecodeError`` with the reason. The weights reader (agent/weights.py), the
topology reader (orchestrator/formats.py) and the scenario reader (orchestrator/faults.py)
open their files here.
"""

from __future__ import annotations

import errno
import json
import os
import stat
from pathlib import Path
from typing import Any

MAX_DEPTH = 64


class FileError(OSError):
    """A file that is not read: ``strerror`` says why in one line."""

    def __init__(self, reason: str) -> None:
        super().__init__(errno.EINVAL, reason)

    def __str__(self) -> str:
        return str(self.strerror)


def read_regular_file(path: str | Path, max_bytes: int) -> bytes:
    """The bytes of ``path``, a regular file of at most ``max_bytes`` bytes (module docstring);
    an unreadable file raises the OSError of the system call."""
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise FileError("not a regular file (a FIFO, a device or a directory)")
        if st.st_size > max_bytes:
            raise FileError(f"{st.st_size} bytes is over the limit of {max_bytes} bytes")
        chunks, total = [], 0
        while True:  # the file may grow while it is read: bound what is read, not the stat
            chunk = os.read(fd, min(1 << 20, max_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
            if total > max_bytes:
                raise FileError(f"more than the limit of {max_bytes} bytes")
        return b"".join(chunks)
    finally:
        os.close(fd)


def json_depth(text: str) -> int:
    """The deepest nesting of brackets outside strings (a linear pre-check, no recursion)."""
    depth = deepest = 0
    in_str = esc = False
    for ch in text:
        if in_str:
            if esc:
                esc = False
            elif ch == "\\":
                esc = True
            elif ch == '"':
                in_str = False
        elif ch == '"':
            in_str = True
        elif ch in "[{":
            depth += 1
            deepest = max(deepest, depth)
        elif ch in "]}":
            depth -= 1
    return deepest


def parse_json(text: str, max_depth: int = MAX_DEPTH) -> Any:
    """``json.loads`` with the checks of the module docstring; ``json.JSONDecodeError``."""
    if json_depth(text) > max_depth:
        raise json.JSONDecodeError(f"nested deeper than {max_depth} levels", text, 0)
    try:
        data = json.loads(text)
    except json.JSONDecodeError:
        raise
    except ValueError as exc:  # an integer over Python's 4,300-digit limit
        reason = str(exc).split(";")[0]
        raise json.JSONDecodeError(f"a number Python cannot read ({reason})", text, 0) from None
    try:
        json.dumps(data, ensure_ascii=False).encode("utf-8")
    except UnicodeEncodeError:
        raise json.JSONDecodeError(
            "a string holds a lone surrogate (such as \\ud800): not valid Unicode", text, 0
        ) from None
    return data


def read_json_file(path: str | Path, max_bytes: int, max_depth: int = MAX_DEPTH) -> Any:
    """Read and parse a JSON file: `read_regular_file`, UTF-8 (BOM skipped), `parse_json`.
    Raises OSError (`FileError` included), UnicodeDecodeError or json.JSONDecodeError."""
    return parse_json(read_regular_file(path, max_bytes).decode("utf-8-sig"), max_depth)
