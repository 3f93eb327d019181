"""A host's worker: joins a run over Zenoh with its own certificate and forks that host's
robots on the orchestrator's request (``orchestrator run --hosts FILE``).

    python3 -m orchestrator.worker --run RUN --name NAME [--dir DIR]
        (started by the orchestrator through the host's ``launch`` command: ssh -T HOST,
        ip netns exec NS)

It makes its own folder under ``DIR`` (default the temporary folder; mode 0700) and starts
a zygote there (orchestrator/zygote.py: the pre-imported parent that forks robots, with
no zenoh session: a session does not survive a fork), whose imports overlap what follows.
Then it reads one JSON line on stdin, its configuration: ``{"address", "router",
"lease_ms", "tls": {"ca", "cert", "key"} (PEM texts) or null, "files": {relative path:
base64}}``, writes the files (its credentials, the weights) and only then
opens its own session, a client of the router, as ``host-<name>``. It subscribes to
``host/<name>/req``, waits until the router hears its ``host/<name>/event`` publisher, and
declares its ``host/<name>/alive`` token. Requests (JSON), and what it answers on
``event``:

* ``{"op": "ports", "ids": [...]}``: a free port on ``address`` for each robot, held until
  its fork -> ``{"event": "ports", "ports": {id: port}}``;
* ``{"op": "spawn", "robots": [{"id", "argv", "files": {path: text}}]}``: writes each
  robot's files (its key mode 0600), forks it with ``argv`` and ``--parent-pid`` (the
  zygote) -> ``{"event": "spawned", "id", "pid"}``, and when it ends ``{"event": "exit",
  "id", "pid", "returncode"}``;
* ``{"op": "signal", "pid", "signal"}``: signals one of its robots by PID (SIGCONT first
  when it is stopped and the signal is SIGINT or SIGTERM);
* ``{"op": "watch", "pid"}``: reports ``{"event": "state", "pid", "frozen"}`` whenever
  that robot stops or resumes (a stall at a round: the agent SIGSTOPs itself);
* ``{"op": "collect"}``: every file of its ``robots/`` folder (logs, outputs) ->
  ``{"event": "file", "path", "data"}`` each (base64), then ``{"event": "collected",
  "files": N}``;
* ``{"op": "close"}``: ends (below).

Each fork and each exit is reported once; when the router hears its ``event`` publisher
again after losing it (its link to the router went and zenoh dialled it again), it reports
every fork and exit anew, since what it sent meanwhile was lost. Every second it reports
its robots' RSS (``{"event": "rss", "rss": {pid: bytes}}``).

It ends on ``close``, when its stdin closes (the launcher is gone: the orchestrator died) or
its zygote dies: it kills what is left of its robots by PID, closes its session and
removes its folder (keys included).
"""

from __future__ import annotations

import base64
import json
import os
import queue
import shutil
import signal
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

#: the longest a worker waits for the router to hear its publisher after its session opens
JOIN_S = 60.0
#: once told to end (stdin closed, SIGTERM), the longest its main thread may take before a
#: watchdog thread kills its robots and zygote by PID and removes its folder itself
GRACE_S = 10.0
RSS_EVERY_S = 1.0


def session_config(cfg: dict[str, Any], folder: Path) -> Any:
    """The worker's zenoh config: a client of the router, TLS with its own certificate."""
    import zenoh

    from agent.security import tls_settings
    from agent.transport import KEEP_ALIVE, SHARED_MEMORY

    conf = zenoh.Config()
    settings: list[tuple[str, object]] = [
        ("mode", "client"),
        ("connect/endpoints", [cfg["router"]]),
        ("scouting/multicast/enabled", False),
        ("transport/link/tx/lease", int(cfg["lease_ms"])),
        ("transport/link/tx/keep_alive", KEEP_ALIVE),
        ("transport/shared_memory/enabled", SHARED_MEMORY),
    ]
    if cfg.get("tls") is not None:
        settings += tls_settings(*(str(folder / n) for n in ("ca.pem", "host.pem", "host.key")))
    for key, value in settings:
        conf.insert_json5(key, json.dumps(value))
    return conf


def _write(folder: Path, rel: str, data: bytes, private: bool = False) -> None:
    from orchestrator.credentials import write_file

    path = (folder / rel).resolve()
    if folder.resolve() not in path.parents:
        raise ValueError(f"file {rel!r} is outside the worker's folder")
    path.parent.mkdir(parents=True, exist_ok=True)
    write_file(path, data, 0o600 if private else 0o644)


def prepare(folder: Path, cfg: dict[str, Any]) -> None:
    """The worker's credentials and the run's files, in its folder."""
    tls = cfg.get("tls")
    if tls is not None:
        for name, text in (("ca.pem", tls["ca"]), ("host.pem", tls["cert"])):
            _write(folder, name, text.encode())
        _write(folder, "host.key", tls["key"].encode(), private=True)
    for rel, data in cfg.get("files", {}).items():
        _write(folder, rel, base64.b64decode(data))


class Reports:
    """The forks and exits a worker has reported: `due` gives each one once."""

    def __init__(self) -> None:
        self.forked: set[int] = set()
        self.ended: set[int] = set()

    def due(self, pids: dict[str, int], codes: dict[int, int]) -> list[dict[str, Any]]:
        """The reports not sent yet for the zygote's ``pids`` (robot -> pid) and exit
        ``codes`` (pid -> status): each fork, then each exit of a reported fork."""
        out: list[dict[str, Any]] = []
        for rid, pid in pids.items():
            if pid not in self.forked:
                self.forked.add(pid)
                out.append({"event": "spawned", "id": rid, "pid": pid})
        for pid, rc in codes.items():
            if pid in self.forked and pid not in self.ended:
                self.ended.add(pid)
                out.append({"event": "exit", "pid": pid, "returncode": rc})
        return out


class Worker:
    """One host's worker (module docstring): the session, the zygote, the requests."""

    def __init__(self, run: str, name: str, where: str | None) -> None:
        from orchestrator.zygote import Zygote

        self.name, self.run = name, run
        self.folder = Path(tempfile.mkdtemp(prefix=f"gnnl2-{run}-{name}-", dir=where))
        (self.folder / "robots").mkdir()
        env = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", **os.environ}
        env["GNNL2_RUN"] = run  # every process of a run carries it (launch.Launcher.env)
        self.zygote = Zygote(env, self.folder / "zygote.out", cwd=self.folder)
        self.cfg: dict[str, Any] = {}
        self.pool: Any = None
        self.ports: dict[str, int] = {}
        self.requests: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.watched: dict[int, bool] = {}  # pid -> stopped, as last reported
        self.reports = Reports()
        self.rejoined = threading.Event()  # the router hears the publisher again: resend
        self.closing = False
        self.session: Any = None
        self.publisher: Any = None
        self.matching: Any = None
        self.subscriber: Any = None
        self.token: Any = None  # kept: a token that is garbage-collected is undeclared

    def configure(self, cfg: dict[str, Any]) -> None:
        """Take the configuration line: the files, the port pool on the host's address."""
        from orchestrator.ports import PortPool

        self.cfg = cfg
        prepare(self.folder, cfg)
        self.pool = PortPool(host=str(cfg["address"]))

    def join(self) -> None:
        """Open the session, subscribe, wait for the router to hear us, declare the token."""
        import zenoh

        from agent import keys

        self.session = zenoh.open(session_config(self.cfg, self.folder))
        self.subscriber = self.session.declare_subscriber(
            keys.host(self.run, self.name, "req"),
            lambda s: self.requests.put(s.payload.to_bytes()),
        )
        # reports must not be dropped when the link is busy (zenoh's default for a put)
        self.publisher = self.session.declare_publisher(
            keys.host(self.run, self.name, "event"),
            congestion_control=zenoh.CongestionControl.BLOCK,
        )
        deadline = time.monotonic() + JOIN_S
        while not self.publisher.matching_status.matching:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the router at {self.cfg['router']} never heard this worker")
            time.sleep(0.01)
        self.token = self.session.liveliness().declare_token(
            keys.host(self.run, self.name, "alive")
        )
        self.matching = self.publisher.declare_matching_listener(self._on_matching)

    def _on_matching(self, status: Any) -> None:
        """Zenoh's thread: the router hears the publisher again (after losing it)."""
        if status.matching:
            self.rejoined.set()

    def send(self, msg: dict[str, Any]) -> None:
        self.publisher.put(json.dumps(msg).encode())

    def handle(self, req: dict[str, Any]) -> None:
        op = req.get("op")
        if op == "ports":
            ports = {rid: self.pool.reserve() for rid in req["ids"]}
            self.ports.update(ports)
            self.send({"event": "ports", "ports": ports})
        elif op == "spawn":
            self._spawn(req["robots"])
        elif op == "signal":
            self._signal(int(req["pid"]), signal.Signals[req["signal"]])
        elif op == "watch":
            self.watched.setdefault(int(req["pid"]), False)
        elif op == "collect":
            self._collect()
        elif op == "close":
            self.closing = True

    def _spawn(self, robots: list[dict[str, Any]]) -> None:
        parent = ["--parent-pid", str(self.zygote.pid)]
        for r in robots:
            for rel, text in r.get("files", {}).items():
                _write(self.folder, rel, text.encode(), private=rel.endswith(".key"))
            port = self.ports.pop(r["id"], None)
            if port is not None:
                self.pool.release(port)
            out = self.folder / "robots" / f"{r['id']}.out"
            self.zygote.request(r["id"], [*r["argv"], *parent], str(out))

    def _signal(self, pid: int, sig: signal.Signals) -> None:
        from orchestrator.procstate import is_frozen

        if pid not in self.zygote.codes and pid in self.zygote.pids.values():
            try:
                if sig in (signal.SIGINT, signal.SIGTERM) and is_frozen(pid):
                    os.kill(pid, signal.SIGCONT)
                os.kill(pid, sig)
            except ProcessLookupError:
                pass

    def _collect(self) -> None:
        files = sorted(p for p in (self.folder / "robots").iterdir() if p.is_file())
        for p in files:
            data = base64.b64encode(p.read_bytes()).decode()
            self.send({"event": "file", "path": f"robots/{p.name}", "data": data})
        self.send({"event": "collected", "files": len(files)})

    def report(self) -> None:
        """Forward the zygote's forks and exits (each once; all of them again after the
        router lost this worker), and watched robots' stops and resumes."""
        from orchestrator.procstate import is_frozen

        if self.rejoined.is_set():
            self.rejoined.clear()
            self.reports = Reports()
        for msg in self.reports.due(dict(self.zygote.pids), dict(self.zygote.codes)):
            if msg["event"] == "exit":
                self.watched.pop(msg["pid"], None)
            self.send(msg)
        for pid, was in list(self.watched.items()):
            now = is_frozen(pid)
            if now != was:
                self.watched[pid] = now
                self.send({"event": "state", "pid": pid, "frozen": now})

    def rss(self) -> None:
        from orchestrator.procstate import rss_bytes

        live = [pid for pid in self.zygote.pids.values() if pid not in self.zygote.codes]
        self.send({"event": "rss", "rss": {str(p): rss_bytes(p) for p in live}})

    def serve(self, stdin_closed: threading.Event) -> None:
        """Requests, reports and RSS until ``close``, stdin's end or the zygote's death."""
        next_rss = time.monotonic() + RSS_EVERY_S
        while not (self.closing or stdin_closed.is_set() or not self.zygote.alive()):
            try:
                self.handle(json.loads(self.requests.get(timeout=0.002 if self.watched else 0.01)))
            except queue.Empty:
                pass
            self.report()
            if time.monotonic() >= next_rss:
                next_rss += RSS_EVERY_S
                self.rss()
        self.report()

    def hard_stop(self) -> None:
        """The watchdog's end: SIGKILL the robots and the zygote by PID, remove the folder."""
        for pid in [*self.zygote.pids.values(), self.zygote.pid]:
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        shutil.rmtree(self.folder, ignore_errors=True)

    def close(self) -> None:
        """Kill what is left of the robots, end the zygote, close the session, remove the
        folder (its keys included)."""
        for pid in self.zygote.pids.values():
            if pid not in self.zygote.codes:
                try:
                    os.kill(pid, signal.SIGKILL)
                except ProcessLookupError:
                    pass
        self.zygote.close()
        if self.pool is not None:
            self.pool.close()
        if self.session is not None:
            self.session.close()
        shutil.rmtree(self.folder, ignore_errors=True)


def _watch_stdin(closed: threading.Event) -> None:
    while sys.stdin.buffer.read(65536):
        pass
    closed.set()


def _watch_term(closed: threading.Event) -> None:
    """SIGTERM (blocked in every thread, taken here): the launcher's parent-death signal."""
    signal.sigwait({signal.SIGTERM})
    closed.set()


def _watchdog(worker: Worker, closed: threading.Event, finished: threading.Event) -> None:
    """Once told to end, give the main thread GRACE_S to close; then end it all by PID (a
    main thread stuck in a zenoh call must not leave robots or keys behind)."""
    closed.wait()
    if not finished.wait(GRACE_S):
        worker.hard_stop()
        os._exit(1)


def main(argv: list[str] | None = None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m orchestrator.worker", description=__doc__)
    ap.add_argument("--run", required=True, help="the run id")
    ap.add_argument("--name", required=True, help="this host's name in the hosts file")
    ap.add_argument("--dir", help="where its folder goes (default: the temporary folder)")
    args = ap.parse_args(argv)
    # SIGTERM is blocked in every thread (each inherits the mask of the thread that starts
    # it: block it first) and taken by one of its own, so it ends the worker whatever its
    # main thread is doing; the zygote unblocks it for itself and its robots
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGTERM})
    worker = Worker(args.run, args.name, args.dir)  # the zygote's imports start now
    closed, finished = threading.Event(), threading.Event()
    threading.Thread(target=_watch_term, args=(closed,), daemon=True).start()
    threading.Thread(target=_watchdog, args=(worker, closed, finished), daemon=True).start()
    try:
        import zenoh  # noqa: F401 - imported while the orchestrator makes the credentials

        line = sys.stdin.buffer.readline()
        if not line.strip():
            raise RuntimeError("no configuration on stdin (the orchestrator is gone)")
        threading.Thread(target=_watch_stdin, args=(closed,), daemon=True).start()
        worker.configure(json.loads(line))
        worker.join()
        worker.serve(closed)
    except Exception as exc:  # noqa: BLE001 - one line for the orchestrator's host file
        print(f"orchestrator.worker: {exc}", file=sys.stderr)
        return 1
    finally:
        worker.close()
        finished.set()
    return 0


if __name__ == "__main__":
    sys.exit(main())
