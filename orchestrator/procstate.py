"""Process states and /proc probes: a tiny module with no dependency beyond the stdlib."""

from __future__ import annotations

import enum
import os


class ProcState(str, enum.Enum):
    """Where a supervised process is in its life."""

    RUNNING = "running"
    FROZEN = "frozen"  # stopped by SIGSTOP (or a job-control stop)
    EXITED = "exited"  # exited by itself (any status)
    SIGNALLED = "signalled"  # ended by a signal (ours or its own)
    GONE = "gone"  # no such process


def _stat_fields(pid: int) -> list[str] | None:
    try:
        with open(f"/proc/{pid}/stat", "rb") as fh:
            raw = fh.read().decode("ascii", "replace")
    except OSError:
        return None
    # comm (field 2) may hold spaces and parentheses: split after its last ')'.
    return raw[raw.rfind(")") + 2 :].split()


def proc_status_letter(pid: int) -> str | None:
    """The kernel's state letter (R, S, D, T, t, Z, ...) or None if there is no process."""
    f = _stat_fields(pid)
    return f[0] if f else None


def proc_start_ticks(pid: int) -> int | None:
    """Start time of ``pid`` in clock ticks since boot: with the pid it names one process."""
    f = _stat_fields(pid)
    return int(f[19]) if f and len(f) > 19 else None


def is_frozen(pid: int) -> bool:
    """True when the process is stopped by a signal (state T)."""
    return proc_status_letter(pid) in ("T", "t")


def is_alive(pid: int, start_ticks: int | None = None) -> bool:
    """Is this process (the same one, when ``start_ticks`` is given) still there, not a zombie?"""
    letter = proc_status_letter(pid)
    if letter is None or letter in ("Z", "X"):
        return False
    return start_ticks is None or proc_start_ticks(pid) == start_ticks


def rss_bytes(pid: int) -> int | None:
    """Resident set size of ``pid`` in bytes, or None."""
    try:
        with open(f"/proc/{pid}/statm", "rb") as fh:
            pages = int(fh.read().split()[1])
    except (OSError, ValueError, IndexError):
        return None
    return pages * os.sysconf("SC_PAGE_SIZE")


def ignores(pid: int, sig: int) -> bool:
    """True when ``pid`` has signal ``sig`` ignored (SIG_IGN: the SigIgn mask of
    /proc/PID/status); False when it does not, or there is no such process."""
    try:
        with open(f"/proc/{pid}/status", "rb") as fh:
            for line in fh:
                if line.startswith(b"SigIgn:"):
                    return bool(int(line.split()[1], 16) >> (sig - 1) & 1)
    except (OSError, ValueError, IndexError):
        return False
    return False
