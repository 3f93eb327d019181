"""CPU by thread of a process, from ``/proc/<pid>/task/*/schedstat`` (nanoseconds; the tick
counts of /proc/<pid>/stat miss much of a short burst). Used by round_cpu.py (inside each
agent) and start_cpu.py."""

from __future__ import annotations

import os


def threads(pid: int | None = None) -> dict[str, tuple[str, float]]:
    """tid -> (thread name, CPU-s so far) of process ``pid`` (default: this one); its main
    thread is named "main", Python's own threads are "python", zenoh's by their names."""
    pid = os.getpid() if pid is None else pid
    got: dict[str, tuple[str, float]] = {}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/comm") as fh:
                name = "main" if int(tid) == pid else fh.read().strip()
            with open(f"/proc/{pid}/task/{tid}/schedstat") as fh:
                got[tid] = (name, int(fh.read().split()[0]) / 1e9)
        except OSError:  # the thread ended meanwhile
            pass
    return got


def by_name(
    after: dict[str, tuple[str, float]], before: dict[str, tuple[str, float]] | None = None
) -> dict[str, float]:
    """CPU-s by thread name from ``before`` (default: the threads' start) to ``after``."""
    out: dict[str, float] = {}
    for tid, (name, s) in after.items():
        out[name] = out.get(name, 0.0) + s - (before or {}).get(tid, (name, 0.0))[1]
    return out
