"""A pre-imported parent that forks one robot per request: robots start in milliseconds.

    python -m orchestrator.zygote     (started by the orchestrator; not for hand use)

The zygote imports what an agent imports (numpy, msgpack, zenoh, agent.runtime) and opens
no Zenoh session (a session opened before a fork is dead in the child). It reads one JSON
request per line on stdin, ``{"id": ROBOT, "argv": [agent flags...], "out": PATH,
"netns": NAME or null}``, forks,
and answers on stdout ``{"event": "spawned", "id": ROBOT, "pid": PID}``; when a child ends it
reaps it and answers ``{"event": "exit", "id": ROBOT, "pid": PID, "returncode": RC}`` (RC as
subprocess gives it: the exit status, or minus the signal). The child:

1. starts its own session (``setsid``: a Ctrl-C reaches only the orchestrator);
2. sets its parent-death signal to SIGKILL (``prctl(PR_SET_PDEATHSIG)``) and then checks
   that its parent is still this zygote (if the zygote died in between, it exits at once:
   no race);
3. under --netns, enters its robot's network namespace (``setns``: every socket and
   thread of its session is then in that namespace, as with ``ip netns exec``);
4. points stdin at /dev/null and stdout and stderr at ``out``, and closes every other
   descriptor (the zygote's pipes);
5. runs exactly the agent's entry point, ``agent.__main__.main(argv)``, and exits with its
   status.

The zygote itself is started with a parent-death signal too (setpriv, like every agent of
the exec path) and exits when its stdin closes, so the orchestrator's no-orphan rule holds
through it: orchestrator gone -> zygote gone -> every robot gone. Each robot is its own OS
process with its own PID, signals (the faults' SIGKILL and SIGSTOP go to it by PID) and log.
"""

from __future__ import annotations

import ctypes
import json
import os
import select
import signal
import sys
from typing import Any

PR_SET_PDEATHSIG = 1


def _child(argv: list[str], out: str, zygote: int, netns: str | None) -> None:
    """In the forked child: never returns."""
    code = 1
    try:
        os.setsid()
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
        if os.getppid() != zygote:  # the zygote died before the death signal was armed
            os._exit(1)
        if netns is not None:
            from orchestrator.netns.nsenter import enter

            enter(netns)
        # as in a fresh interpreter: SIGCHLD default, SIGPIPE ignored (Python's own start-up)
        signal.signal(signal.SIGCHLD, signal.SIG_DFL)
        signal.signal(signal.SIGPIPE, signal.SIG_IGN)
        null = os.open(os.devnull, os.O_RDONLY)
        fd = os.open(out, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o644)
        os.dup2(null, 0)
        os.dup2(fd, 1)
        os.dup2(fd, 2)
        os.closerange(3, 65536)
        sys.stdin = open(0, closefd=False)  # noqa: SIM115 - the process's own fds
        sys.stdout = open(1, "w", buffering=1, closefd=False)  # noqa: SIM115
        sys.stderr = open(2, "w", buffering=1, closefd=False)  # noqa: SIM115
        from agent.__main__ import main

        code = main(argv)
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else 1
    except BaseException:  # noqa: BLE001 - report, then exit: never return into the zygote
        import traceback

        traceback.print_exc()
    finally:
        try:
            sys.stdout.flush()
            sys.stderr.flush()
        finally:
            os._exit(code)


def _send(msg: dict[str, Any]) -> None:
    os.write(1, (json.dumps(msg) + "\n").encode())


def serve() -> int:
    """The zygote's loop: fork on request, report exits, end when stdin closes."""
    # a host's worker starts it with SIGTERM blocked (orchestrator/worker.py): not its robots
    signal.pthread_sigmask(signal.SIG_UNBLOCK, {signal.SIGTERM})
    import agent.__main__  # noqa: F401 - pre-import: the point of the zygote
    import agent.runtime  # noqa: F401

    me = os.getpid()
    names: dict[int, str] = {}
    buf = b""
    stdin_open = True
    warmed = False
    while stdin_open or names:
        ready, _, _ = select.select([0] if stdin_open else [], [], [], 0.02)
        if ready:
            chunk = os.read(0, 65536)
            if not chunk:
                stdin_open = False
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if not line.strip():
                    continue
                req = json.loads(line)
                if not warmed:  # the first robot's start-up, once, here (agent.__main__.warm)
                    agent.__main__.warm(list(req["argv"]))
                    warmed = True
                pid = os.fork()
                if pid == 0:
                    _child(list(req["argv"]), str(req["out"]), me, req.get("netns"))
                names[pid] = req["id"]
                _send({"event": "spawned", "id": req["id"], "pid": pid})
        while names:
            try:
                pid, status = os.waitpid(-1, os.WNOHANG)
            except ChildProcessError:
                break
            if pid == 0:
                break
            rc = -os.WTERMSIG(status) if os.WIFSIGNALED(status) else os.WEXITSTATUS(status)
            _send({"event": "exit", "id": names.pop(pid, "?"), "pid": pid, "returncode": rc})
        if not stdin_open and names:  # the orchestrator is gone: take the robots along
            for pid in names:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
    return 0


if __name__ == "__main__":
    sys.exit(serve())


# -- the orchestrator's side ------------------------------------------------------------------


class ForkedProcess:
    """A robot forked by the zygote, with the part of `subprocess.Popen` the supervisor uses
    (``pid``, ``poll``, ``returncode``). Its exit status comes from the zygote's report; if
    the zygote is gone without one, /proc says whether the process still exists."""

    def __init__(self, zygote: Zygote, name: str, pid: int) -> None:
        self.zygote, self.name, self.pid = zygote, name, pid
        self.returncode: int | None = None

    def poll(self) -> int | None:
        if self.returncode is None:
            rc = self.zygote.codes.get(self.pid)
            if rc is None and not self.zygote.alive():
                from orchestrator.procstate import is_alive

                if not is_alive(self.pid, None):
                    rc = -signal.SIGKILL  # died with the zygote, unreported
            self.returncode = rc
        return self.returncode


class Zygote:
    """The zygote process (see the module docstring) and its reports, read by a thread that
    only stores them (no lock is shared with the caller's thread: the thread also puts each
    forked robot's name on a `queue.SimpleQueue`, which has none at the Python level, so
    `wait_for` sleeps until a report instead of polling)."""

    def __init__(
        self,
        env: dict[str, str],
        output: str | os.PathLike[str],
        die_with_parent: bool = True,
        cwd: str | os.PathLike[str] | None = None,
    ):
        import queue
        import threading

        from orchestrator.helper import start_helper

        self.popen = start_helper("orchestrator.zygote", output, env, die_with_parent, cwd)
        self.pids: dict[str, int] = {}
        self.codes: dict[int, int] = {}
        self._forked: queue.SimpleQueue[str] = queue.SimpleQueue()
        self._reader = threading.Thread(target=self._read, name="zygote-reader", daemon=True)
        self._reader.start()

    @property
    def pid(self) -> int:
        return self.popen.pid

    def _read(self) -> None:
        assert self.popen.stdout is not None
        for line in self.popen.stdout:
            try:
                msg = json.loads(line)
            except ValueError:
                continue
            if msg.get("event") == "spawned":
                self.pids[msg["id"]] = int(msg["pid"])
                self._forked.put(msg["id"])
            elif msg.get("event") == "exit":
                self.codes[int(msg["pid"])] = int(msg["returncode"])

    def alive(self) -> bool:
        return self.popen.poll() is None

    def request(self, name: str, argv: list[str], output: str, netns: str | None = None) -> None:
        """Ask for robot ``name`` (the agent with flags ``argv``, in network namespace
        ``netns`` if given); `wait_for` gives it."""
        assert self.popen.stdin is not None
        request = {"id": name, "argv": argv, "out": str(output), "netns": netns}
        self.popen.stdin.write((json.dumps(request) + "\n").encode())
        self.popen.stdin.flush()

    def wait_for(self, name: str, timeout: float = 30.0) -> ForkedProcess:
        """The robot requested as ``name``, once the zygote has forked it."""
        import queue
        import time

        deadline = time.monotonic() + timeout
        while name not in self.pids:
            left = deadline - time.monotonic()
            if not self.alive() or left <= 0:
                raise RuntimeError(f"the zygote did not fork robot {name!r} (see its output)")
            try:  # woken by the next report (this robot's or another's), or re-check alive
                self._forked.get(timeout=min(left, 0.05))
            except queue.Empty:
                pass
        return ForkedProcess(self, name, self.pids[name])

    def close(self, timeout: float = 5.0) -> None:
        """End the zygote (its robots have ended, or it takes them along)."""
        import subprocess

        if self.popen.stdin is not None and not self.popen.stdin.closed:
            try:
                self.popen.stdin.close()
            except OSError:
                pass
        try:
            self.popen.wait(timeout)
        except subprocess.TimeoutExpired:
            self.popen.kill()
            self.popen.wait(timeout)
