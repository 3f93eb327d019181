"""Spawn and end child processes: subprocess only, every wait bounded, no PID left behind.

Shutdown escalates SIGINT -> SIGTERM -> SIGKILL with explicit timeouts (a frozen child
gets SIGCONT with each signal, or it could not act on it). Children run in their own
session (Ctrl-C reaches only the orchestrator, which then stops them in order) and, where
``setpriv`` exists, with a parent-death signal (SIGKILL), so even a SIGKILLed orchestrator
leaves no agent behind. Children are only ever signalled by PID, never by name.
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import subprocess
import threading
import time
import weakref
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from orchestrator.helper import SETPRIV as _SETPRIV
from orchestrator.procstate import (
    ProcState,
    ignores,
    is_alive,
    is_frozen,
    proc_start_ticks,
    rss_bytes,
)

_LIVE: weakref.WeakSet[Supervisor] = weakref.WeakSet()
#: runs a command with SIGINT ignored (SIG_IGN survives exec): `Supervisor.spawn`'s
#: ``quiet_start``
_IGNORE_INT = ("/bin/sh", "-c", 'trap "" INT; exec "$0" "$@"')


@dataclass
class Child:
    """One supervised process."""

    name: str
    argv: list[str]
    popen: Any  # subprocess.Popen, or a zygote's ForkedProcess (pid, poll, returncode)
    started: float
    start_ticks: int | None
    ended: float | None = None
    signals_sent: list[str] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    @property
    def returncode(self) -> int | None:
        return self.popen.returncode

    def poll(self) -> int | None:
        """Reap without blocking; returns the exit status once it ended."""
        rc = self.popen.poll()
        if rc is not None and self.ended is None:
            self.ended = time.monotonic()
        return rc

    @property
    def remote(self) -> bool:
        """Forked by a host's worker (orchestrator/hosts.py): signalled and watched by it."""
        return bool(getattr(self.popen, "remote", False))

    @property
    def frozen(self) -> bool:
        """Stopped (SIGSTOP): from /proc, or as a remote robot's worker reports it."""
        return self.popen.frozen() if self.remote else is_frozen(self.pid)

    @property
    def state(self) -> ProcState:
        rc = self.poll()
        if rc is None:
            return ProcState.FROZEN if self.frozen else ProcState.RUNNING
        return ProcState.SIGNALLED if rc < 0 else ProcState.EXITED

    @property
    def running(self) -> bool:
        return self.poll() is None

    @property
    def exit_signal(self) -> str | None:
        """Name of the signal that ended it (SIGKILL, ...), if one did."""
        rc = self.returncode
        if rc is None or rc >= 0:
            return None
        try:
            return signal.Signals(-rc).name
        except ValueError:
            return f"signal {-rc}"

    def send(self, sig: signal.Signals) -> bool:
        """Signal this child by PID if it is still ours and running (a remote one through its
        worker); True if sent."""
        if self.poll() is not None:
            return False
        if self.remote:
            if not self.popen.signal(sig):
                return False
        else:
            try:
                os.kill(self.pid, sig)
            except ProcessLookupError:
                return False
        self.signals_sent.append(sig.name)
        return True

    def rss(self) -> int | None:
        if not self.running:
            return None
        return self.popen.rss() if self.remote else rss_bytes(self.pid)


@contextlib.contextmanager
def signals_handled_by(handler: Any) -> Iterator[dict[signal.Signals, Any] | None]:
    """SIGINT and SIGTERM go to ``handler`` inside the block (main thread only; elsewhere a
    no-op that yields None); the handlers in place before are restored at its end, and
    yielded (by signal) so the caller can act on them."""
    if threading.current_thread() is not threading.main_thread():
        yield None
        return
    old = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield old
    finally:
        for s, previous in old.items():
            signal.signal(s, previous)


@contextlib.contextmanager
def signals_deferred() -> Iterator[None]:
    """Hold SIGINT and SIGTERM (main thread only) until the block ends, then act on the
    first that came with the handler that was in place. The handlers, not the signal mask,
    are swapped, so a child spawned meanwhile starts with the usual signals."""
    pending: list[int] = []
    with signals_handled_by(lambda signum, frame: pending.append(signum)) as old:
        yield
    if pending and old is not None:
        handler = old[signal.Signals(pending[0])]
        if callable(handler):
            handler(pending[0], None)
        elif handler == signal.SIG_DFL:
            os.kill(os.getpid(), pending[0])


class Supervisor:
    """Starts children with `subprocess` and guarantees they are gone at the end."""

    def __init__(self, die_with_parent: bool = True) -> None:
        self.children: dict[str, Child] = {}
        self.die_with_parent = die_with_parent and _SETPRIV is not None
        self.zygote: Any = None  # orchestrator.zygote.Zygote, once a child is forked
        self._lock = threading.Lock()
        _LIVE.add(self)

    def spawn(
        self,
        name: str,
        argv: Sequence[str],
        output: Path | None = None,
        env: Mapping[str, str] | None = None,
        cwd: str | Path | None = None,
        quiet_start: bool = False,
    ) -> Child:
        """Start ``argv`` as child ``name``; stdout and stderr go to ``output`` (or nowhere).

        ``quiet_start``: the child starts with SIGINT ignored, for a program that sets its
        own SIGINT handler first thing (the agent: agent/__main__.py). A Python interpreter
        then has no KeyboardInterrupt to print while it starts, and `stop_all` sends a
        child that still ignores SIGINT a SIGTERM instead (it dies quietly at once)."""
        if name in self.children:
            raise ValueError(f"child {name!r} already spawned")
        cmd = [*_IGNORE_INT, *argv] if quiet_start else list(argv)
        if self.die_with_parent:
            cmd = [str(_SETPRIV), "--pdeathsig", "KILL", "--", *cmd]
        out: IO[bytes] | int = subprocess.DEVNULL
        if output is not None:
            output.parent.mkdir(parents=True, exist_ok=True)
            out = open(output, "wb")  # noqa: SIM115 - handed to the child, closed below
        # SIGINT / SIGTERM wait (in the main thread) until the child is recorded: a Ctrl-C
        # that lands between "the process exists" and "it is in self.children" would
        # otherwise leave a robot nobody stops
        with signals_deferred():
            try:
                popen = subprocess.Popen(
                    cmd,
                    stdin=subprocess.DEVNULL,
                    stdout=out,
                    stderr=subprocess.STDOUT,
                    env=dict(env) if env is not None else None,
                    cwd=cwd,
                    start_new_session=True,
                    close_fds=True,
                )
            finally:
                if not isinstance(out, int):
                    out.close()
            child = Child(name, list(argv), popen, time.monotonic(), proc_start_ticks(popen.pid))
            with self._lock:
                self.children[name] = child
        return child

    def spawn_forked(
        self, robots: Sequence[tuple[str, Sequence[str], list[str], Path, str | None]]
    ) -> list[Child]:
        """Fork children ``(name, argv, flags, output, netns)`` from the zygote (started on
        first use), each running the agent with ``flags`` (in network namespace ``netns``
        if not None); ``argv`` is the command it stands for (recorded, as for `spawn`). All
        requests go out first, then the pids are collected: the zygote forks while the
        first robots start."""
        from orchestrator.zygote import Zygote

        for name, *_ in robots:
            if name in self.children:
                raise ValueError(f"child {name!r} already spawned")
        if not robots:
            return []
        if self.zygote is None:
            self.start_zygote(robots[0][3].parent / "zygote.out")
        assert isinstance(self.zygote, Zygote)
        out = []
        with signals_deferred():
            for name, _, flags, output, netns in robots:
                output.parent.mkdir(parents=True, exist_ok=True)
                self.zygote.request(name, flags, str(output), netns)
            for name, argv, *_ in robots:
                proc = self.zygote.wait_for(name)
                child = Child(name, list(argv), proc, time.monotonic(), proc_start_ticks(proc.pid))
                with self._lock:
                    self.children[name] = child
                out.append(child)
        return out

    def adopt(self, name: str, argv: Sequence[str], popen: Any) -> Child:
        """Record child ``name`` started elsewhere (a host's worker forked it: ``popen`` is
        its orchestrator.hosts.RemoteProcess); it is stopped and waited for as the others."""
        if name in self.children:
            raise ValueError(f"child {name!r} already spawned")
        child = Child(name, list(argv), popen, time.monotonic(), None)
        with self._lock:
            self.children[name] = child
        return child

    def start_zygote(self, output: Path, env: Mapping[str, str] | None = None) -> int:
        """Start the zygote (orchestrator/zygote.py) now, with ``env`` (its robots inherit
        it); its pid (the robots' parent)."""
        from orchestrator.zygote import Zygote

        if self.zygote is None:
            env = dict(os.environ if env is None else env)
            output.parent.mkdir(parents=True, exist_ok=True)
            with signals_deferred():
                self.zygote = Zygote(env, output, self.die_with_parent)
        return int(self.zygote.pid)

    def close_zygote(self) -> None:
        if self.zygote is not None:
            self.zygote.close()

    def __getitem__(self, name: str) -> Child:
        return self.children[name]

    def running(self) -> list[Child]:
        return [c for c in self.children.values() if c.running]

    def wait_all(self, timeout: float, children: Iterable[Child] | None = None) -> bool:
        """Wait (bounded) until the children have ended; True if they all did."""
        todo = list(self.children.values() if children is None else children)
        deadline = time.monotonic() + timeout
        delay = 0.001
        while True:
            todo = [c for c in todo if c.running]
            if not todo:
                return True
            if time.monotonic() >= deadline:
                return False
            time.sleep(min(delay, max(0.0, deadline - time.monotonic())))
            delay = min(delay * 2, 0.02)

    def stop_all(
        self, int_timeout: float = 2.0, term_timeout: float = 2.0, kill_timeout: float = 5.0
    ) -> dict[str, str]:
        """SIGINT, then SIGTERM, then SIGKILL whatever still runs; returns, per child that was
        running, the signal that ended it ("SIGINT", "SIGTERM", "SIGKILL" or "unkillable").
        A child that ignores SIGINT gets SIGTERM in the first step."""
        how: dict[str, str] = {}
        for sig, timeout in (
            (signal.SIGINT, int_timeout),
            (signal.SIGTERM, term_timeout),
            (signal.SIGKILL, kill_timeout),
        ):
            live = self.running()
            if not live:
                break
            for c in live:  # a remote robot's worker resumes a stopped one itself
                if not c.remote and is_frozen(c.pid) and sig != signal.SIGKILL:
                    c.send(signal.SIGCONT)
                this = sig
                if sig == signal.SIGINT and not c.remote and ignores(c.pid, signal.SIGINT):
                    this = signal.SIGTERM  # still starting (`spawn`'s quiet_start), or deaf
                if c.send(this):
                    how[c.name] = this.name
            self.wait_all(timeout, live)
        for c in self.running():
            how[c.name] = "unkillable"
        self.close_zygote()
        return how

    def leftover(self) -> list[int]:
        """PIDs of children that are still alive (same process, checked by start time)."""
        return [
            c.pid
            for c in self.children.values()
            if c.poll() is None and (c.remote or is_alive(c.pid, c.start_ticks))
        ]

    def kill_all_now(self) -> None:
        """Last resort (interpreter exit): SIGKILL and reap every running child."""
        for c in self.running():
            c.send(signal.SIGKILL)
        self.wait_all(5.0)

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop_all()


@atexit.register
def _kill_leftovers() -> None:
    for sup in list(_LIVE):
        sup.kill_all_now()
