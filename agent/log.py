"""The per-robot log: JSON lines, each record written with one write(2) as soon as it is made.

A robot killed at any moment leaves a file that is valid JSON lines up to its last record.
"""

from __future__ import annotations

import json
import os
import time
from typing import Any


class LogError(OSError):
    """The log file cannot be opened or written."""


class JsonLog:
    """Append JSON records to a file (or stdout for ``-``), one line and one syscall each."""

    def __init__(self, path: str) -> None:
        self.path = path
        if path == "-":
            self._fd, self._own = 1, False
        else:
            try:
                parent = os.path.dirname(path)
                if parent:
                    os.makedirs(parent, exist_ok=True)
                self._fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND | os.O_TRUNC, 0o644)
            except OSError as exc:
                raise LogError(f"{path}: cannot open log ({exc.strerror or exc})") from None
            self._own = True

    def write(self, record: dict[str, Any]) -> None:
        """Write one record; ``time`` (Unix seconds) is added when absent."""
        record.setdefault("time", time.time())
        data = (json.dumps(record, separators=(",", ":")) + "\n").encode()
        view = memoryview(data)
        while view:
            view = view[os.write(self._fd, view) :]

    @property
    def closed(self) -> bool:
        """The file was closed (`close`)."""
        return self._fd < 0

    def close(self) -> None:
        """Close the file (stdout is left open)."""
        if self._own and self._fd >= 0:
            os.close(self._fd)
            self._fd = -1
