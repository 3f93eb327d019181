"""Progress shown while the orchestrator waits: one updating line on a terminal, else milestones."""

from __future__ import annotations

import sys
import time
from typing import TextIO


class Progress:
    """Writes ``ready 7/10 | rounds 3..5 of 8`` (throttled) or milestone lines."""

    def __init__(self, enabled: bool, stream: TextIO | None = None) -> None:
        self.enabled = enabled
        self.stream = stream or sys.stderr
        self.tty = enabled and self.stream.isatty()
        self._last = 0.0
        self._shown = False

    def milestone(self, text: str) -> None:
        if not self.enabled:
            return
        self._clear()
        print(text, file=self.stream, flush=True)

    def update(self, text: str) -> None:
        if not self.tty:
            return
        now = time.monotonic()
        if now - self._last < 0.1:
            return
        self._last = now
        self.stream.write("\r" + text[:100].ljust(60))
        self.stream.flush()
        self._shown = True

    def _clear(self) -> None:
        if self._shown:
            self.stream.write("\r" + " " * 100 + "\r")
            self.stream.flush()
            self._shown = False

    def close(self) -> None:
        self._clear()
