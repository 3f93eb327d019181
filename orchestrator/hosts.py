"""The orchestrator's side of ``--hosts``: one worker per host (orchestrator/worker.py),
started through the host's ``launch`` command and driven over the router session.

    hosts = HostRun(plan, run_dir)
    hosts.attach(control.session)            # its subscribers on the router
    hosts.start()                            # every worker, first thing in the run
    hosts.configure(router_endpoint)         # its configuration on stdin, once the router is
    failed = hosts.wait_joined(deadline)     # host -> why its worker never joined
    ports = hosts.reserve_ports(deadline)    # robot -> a free port on its host
    procs = hosts.spawn(robots, deadline, alive)  # robot -> RemoteProcess; at most
                                             # START_WINDOW forked and not yet alive
    ...
    hosts.collect(timeout)                   # every log and output into runs/<id>/robots/
    hosts.close(timeout)                     # each worker ends, removing its folder

Each remote robot is a `RemoteProcess`: the part of `subprocess.Popen` the supervisor uses,
its signals sent by its worker (by PID, on that host), its exit status, stops and RSS
reported by it. A worker whose launcher exited took its robots along (its zygote and
robots die with it). A worker whose token vanished while its launcher runs has lost its link
to the router, not its robots: they are waited for as before (their own links and results),
the worker reports every fork and exit again once it is back, and the run's report says so
in one line per host (orchestrator/outages.py; ``hosts.lines(t0)``).
"""

from __future__ import annotations

import base64
import json
import os
import signal
import subprocess
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any

from agent import keys
from orchestrator.helper import SETPRIV
from orchestrator.hostsfile import Host
from orchestrator.outages import Outages
from orchestrator.plan import Plan
from orchestrator.rundir import RunDir

#: robots forked on the hosts whose router link is not up yet, at most. The router's TLS
#: listener (zenoh 1.10) runs 64 handshakes at once and pauses 100 ms after each failed one;
#: a robot that waits longer than its open timeout (10 s) for the router closes its dial and
#: dials again, and each closed dial costs that pause later. With every host's robots
#: forked at once, 1,000 robots over 4 hosts never got ready (docs/scale.md, "Several hosts")
START_WINDOW = 64
#: a robot holds its place in the window until its alive token is seen, it exits, or this
#: long after its fork was asked for (a robot that never reaches the router)
SLOT_S = 10.0


class RemoteProcess:
    """A robot forked by a host's worker (see the module docstring)."""

    remote = True

    def __init__(self, hosts: HostRun, host: str, name: str, pid: int) -> None:
        self.hosts, self.host, self.name, self.pid = hosts, host, name, pid
        self.returncode: int | None = None
        self._watching = False

    def poll(self) -> int | None:
        if self.returncode is None:
            rc = self.hosts.codes.get((self.host, self.pid))
            if rc is None and not self.hosts.worker_alive(self.host):
                rc = -signal.SIGKILL  # its worker is gone, and its robots with it
            self.returncode = rc
        return self.returncode

    def signal(self, sig: signal.Signals) -> bool:
        """Ask its worker to send ``sig``; True if the request went out."""
        if self.poll() is not None:
            return False
        self.hosts.request(self.host, {"op": "signal", "pid": self.pid, "signal": sig.name})
        return True

    def frozen(self) -> bool:
        """Stopped, as its worker last reported (the first call asks it to watch)."""
        if not self._watching:
            self._watching = True
            self.hosts.request(self.host, {"op": "watch", "pid": self.pid})
        return self.hosts.frozen.get((self.host, self.pid), False)

    def rss(self) -> int | None:
        return self.hosts.rss.get((self.host, self.pid))


class HostRun:
    """The workers of one run (module docstring). Zenoh's threads store what the workers
    report (dicts keyed by host, or by (host, pid): PIDs of different hosts may be equal);
    the caller's thread reads them while it waits, polling, every wait bounded."""

    def __init__(self, plan: Plan, run_dir: RunDir) -> None:
        assert plan.hostsfile is not None
        self.plan, self.dir = plan, run_dir
        # what every process of the run carries (launch.Launcher.env): the launchers get it
        # (a worker on this machine passes it on; one on another host sets GNNL2_RUN itself)
        self.env = {"GNNL2_RUN": plan.run_id, "GNNL2_ORCHESTRATOR": str(os.getpid())}
        self.env.update({var: "1" for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")})
        self.hosts: dict[str, Host] = {h.name: h for h in plan.hostsfile.hosts}
        self.placed: dict[str, list[str]] = {h: [] for h in self.hosts}
        for rid in plan.topology.ids:
            self.placed[plan.placement[rid]].append(rid)
        self.launchers: dict[str, subprocess.Popen[bytes]] = {}
        self.joined: set[str] = set()
        self.gone: set[str] = set()  # hosts whose token is down now
        self.outages = Outages()
        self.closing = False  # from `close` on, a token's end or a launcher's is no news
        self.ports: dict[str, int] = {}
        self.pids: dict[str, int] = {}
        self.codes: dict[tuple[str, int], int] = {}
        self.frozen: dict[tuple[str, int], bool] = {}
        self.rss: dict[tuple[str, int], int] = {}
        self.collected: set[str] = set()
        self.files = 0
        self._session: Any = None
        self._handles: list[Any] = []
        self._polled: dict[str, float] = {}  # host -> when its launcher was last polled
        self._running: dict[str, bool] = {}

    def output(self, host: str) -> Path:
        """Where the host's worker's stderr (through its launcher) goes."""
        return self.dir.root / "hosts" / f"{host}.out"

    def attach(self, session: Any) -> None:
        """Subscribe, on the router session, to the workers' tokens and reports."""
        run = self.plan.run_id
        self._session = session
        live = session.liveliness()
        self._handles += [
            live.declare_subscriber(keys.all_hosts(run, "alive"), self._on_token, history=True),
            session.declare_subscriber(keys.all_hosts(run, "event"), self._on_event),
        ]

    def _on_token(self, sample: Any) -> None:
        import zenoh

        host = keys.parse_host(self.plan.run_id, str(sample.key_expr))
        if host in self.hosts:
            if sample.kind == zenoh.SampleKind.PUT:
                self.joined.add(host)
                if host in self.gone:
                    self.gone.discard(host)
                    self.outages.back(host, time.monotonic())
            elif host not in self.gone and not self.closing:
                self.gone.add(host)
                self.outages.lost(host, time.monotonic())

    def _on_event(self, sample: Any) -> None:
        host = keys.parse_host(self.plan.run_id, str(sample.key_expr))
        if host not in self.hosts:
            return
        try:
            msg = json.loads(sample.payload.to_bytes())
            self._apply(host, msg)
        except (ValueError, KeyError, TypeError, OSError):
            return  # a malformed report is dropped (the ACL lets only that host's worker put)

    def _apply(self, host: str, msg: dict[str, Any]) -> None:
        event = msg["event"]
        if event == "ports":
            self.ports.update({rid: int(p) for rid, p in msg["ports"].items()})
        elif event == "spawned":
            self.pids[str(msg["id"])] = int(msg["pid"])
        elif event == "exit":
            self.codes[(host, int(msg["pid"]))] = int(msg["returncode"])
        elif event == "state":
            self.frozen[(host, int(msg["pid"]))] = bool(msg["frozen"])
        elif event == "rss":
            for pid, rss in msg["rss"].items():
                if rss is not None:
                    self.rss[(host, int(pid))] = int(rss)
        elif event == "file":
            name = Path(str(msg["path"])).name
            if str(msg["path"]) == f"robots/{name}" and name.split(".")[0] in self.placed[host]:
                (self.dir.root / "robots" / name).write_bytes(base64.b64decode(msg["data"]))
                self.files += 1
        elif event == "collected":
            self.collected.add(host)

    def _config(self, host: Host, router: str) -> dict[str, Any]:
        """A worker's configuration line: the run, its credentials, the weights."""
        plan = self.plan
        tls = None
        creds = plan.credentials
        if creds is not None:
            c = creds.host(host.name)
            tls = {"ca": creds.ca.read_text(), "cert": c.cert.read_text(), "key": c.key.read_text()}
        files = {}
        if plan.weights is not None:
            w = Path(plan.options.weights)
            files[f"weights/{w.name}"] = base64.b64encode(w.read_bytes()).decode()
        return {
            "address": host.address, "router": router, "lease_ms": int(plan.options.lease_ms or 0),
            "tls": tls, "files": files,
        }  # fmt: skip

    def start(self) -> None:
        """Start every host's worker through its launcher (first thing in a run: its
        imports and its zygote's overlap the credentials and the router's open)."""
        for name, host in self.hosts.items():
            if not self.placed[name]:
                continue
            cmd = [*host.worker_command(), "--run", self.plan.run_id, "--name", name]
            if host.dir is not None:
                cmd += ["--dir", host.dir]
            if SETPRIV is not None and self.plan.options.die_with_parent:
                # TERM, not KILL: the worker then ends as on close (its robots, its folder)
                cmd = [SETPRIV, "--pdeathsig", "TERM", "--", *cmd]
            out = self.output(name)
            out.parent.mkdir(parents=True, exist_ok=True)
            with open(out, "wb") as err:
                proc = subprocess.Popen(
                    cmd, stdin=subprocess.PIPE, stdout=subprocess.DEVNULL, stderr=err,
                    env={**os.environ, **self.env}, start_new_session=True, close_fds=True,
                )  # fmt: skip
            self.launchers[name] = proc

    def configure(self, router: str) -> None:
        """Send each worker its configuration line on stdin (the pipe stays open: the
        worker ends when it closes)."""
        for name, proc in self.launchers.items():
            line = json.dumps(self._config(self.hosts[name], router)) + "\n"
            try:
                assert proc.stdin is not None
                proc.stdin.write(line.encode())
                proc.stdin.flush()
            except OSError:
                pass  # the launcher is gone already: wait_joined says why

    def worker_alive(self, host: str) -> bool:
        """Its launcher runs (its token may be down: a lost link to the router, module
        docstring); the launcher is polled at most every 0.2 s (the run's waits ask for
        every robot, and a busy main thread holds the GIL that the router's callbacks need)."""
        now = time.monotonic()
        if now - self._polled.get(host, -1.0) >= 0.2:
            proc = self.launchers.get(host)
            self._polled[host] = now
            rc = None if proc is None else proc.poll()
            self._running[host] = proc is not None and rc is None
            if rc is not None and host in self.joined and not self.closing:
                self.outages.exited(host, rc, now, self._last_line(host))
        return self._running[host]

    def lines(self, t0: float) -> dict[str, tuple[str, tuple[str, ...]]]:
        """Host -> one line on its worker's lost links and exit, and the robots it counts
        killed (orchestrator/outages.py)."""
        return self.outages.lines(t0, self.placed)

    def _last_line(self, host: str) -> str:
        try:
            lines = self.output(host).read_text(errors="replace").strip().splitlines()
        except OSError:
            lines = []
        return lines[-1] if lines else "no output"

    def wait_joined(self, deadline: float) -> dict[str, str]:
        """Until every started worker's token is seen; host -> why it never joined."""
        todo = set(self.launchers)
        while time.monotonic() < deadline:
            if all(self.launchers[h].poll() is not None for h in todo - self.joined):
                break  # every worker joined, or exited (it never will)
            time.sleep(0.01)
        why = {}
        for h in sorted(todo - self.joined):
            rc = self.launchers[h].poll()
            router = self.plan.options.router
            how = f"exited with status {rc} before it joined" if rc is not None else "never joined"
            why[h] = (
                f"its worker ({' '.join(self.hosts[h].worker_command())}) {how} the router at "
                f"{router}: {self._last_line(h)} (its output: {self.output(h)})"
            )
        return why

    def request(self, host: str, msg: dict[str, Any]) -> None:
        import zenoh

        if self._session is not None:  # blocking, not dropped when the link is busy
            key, block = keys.host(self.plan.run_id, host, "req"), zenoh.CongestionControl.BLOCK
            self._session.put(key, json.dumps(msg).encode(), congestion_control=block)

    def _wait(self, done: Any, deadline: float) -> bool:
        while not done():
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.02)
        return True

    def reserve_ports(self, hosts: set[str], deadline: float) -> dict[str, int]:
        """Robot -> a free port on its host, held by its worker until the robot's fork."""
        want = [rid for h in sorted(hosts) for rid in self.placed[h]]
        for h in sorted(hosts):
            self.request(h, {"op": "ports", "ids": self.placed[h]})
        self._wait(lambda: all(rid in self.ports for rid in want), deadline)
        return {rid: self.ports[rid] for rid in want if rid in self.ports}

    def spawn(
        self,
        robots: Mapping[str, tuple[list[str], dict[str, str]]],
        deadline: float,
        alive: Callable[[], set[str]] = set,
    ) -> dict[str, RemoteProcess]:
        """Fork each robot (agent flags, its files) on its host, in the order given (the
        topology file's), at most START_WINDOW at a time whose router link is not up yet
        (``alive``: the robots whose alive token the router has seen); robot -> its
        process, for every robot its worker forked by ``deadline``."""
        order, todo = list(robots), 0
        waiting: dict[str, float] = {}  # robot -> when its fork was asked for
        while todo < len(order) or not all(rid in self.pids for rid in robots):
            now = time.monotonic()
            if now >= deadline:
                break
            seen = alive()
            for rid in [r for r, t in waiting.items() if r in seen or now - t > SLOT_S]:
                del waiting[rid]
            for rid in [r for r in waiting if self._exited(r)]:
                del waiting[rid]
            batch = order[todo : todo + START_WINDOW - len(waiting)]
            if batch:
                todo += len(batch)
                waiting.update(dict.fromkeys(batch, now))
                self._request_spawn({rid: robots[rid] for rid in batch})
            time.sleep(0.02)
        return {
            rid: RemoteProcess(self, self.plan.placement[rid], rid, self.pids[rid])
            for rid in robots
            if rid in self.pids
        }

    def _exited(self, rid: str) -> bool:
        pid = self.pids.get(rid)
        return pid is not None and (self.plan.placement[rid], pid) in self.codes

    def _request_spawn(self, robots: Mapping[str, tuple[list[str], dict[str, str]]]) -> None:
        by_host: dict[str, list[dict[str, Any]]] = {}
        for rid, (argv, files) in robots.items():
            entry = {"id": rid, "argv": argv, "files": files}
            by_host.setdefault(self.plan.placement[rid], []).append(entry)
        for h, entries in by_host.items():
            self.request(h, {"op": "spawn", "robots": entries})

    def collect(self, timeout: float) -> bool:
        """Every worker's robots' logs and outputs into the run directory; True if all came.
        A worker whose link to the router is down is given half the time to come back."""
        end = time.monotonic() + timeout
        live = {h for h in self.joined if self.worker_alive(h)}
        self._wait(lambda: not live & self.gone, time.monotonic() + timeout / 2)
        live -= self.gone
        for h in sorted(live):
            self.request(h, {"op": "collect"})
        return self._wait(lambda: live <= self.collected, end)

    def close(self, timeout: float) -> None:
        """End every worker (``close``, then its stdin, then SIGKILL of its launcher by PID)."""
        self.closing = True
        for h in sorted(self.joined):
            self.request(h, {"op": "close"})
        for h in list(self._handles):
            try:
                h.undeclare()
            except Exception:  # noqa: BLE001 - best effort: the router session closes next
                pass
        self._handles = []
        for proc in self.launchers.values():
            stdin: IO[bytes] | None = proc.stdin
            try:
                if stdin is not None:
                    stdin.close()
            except OSError:
                pass
        end = time.monotonic() + timeout
        for proc in self.launchers.values():
            try:
                proc.wait(max(0.1, end - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.kill(proc.pid, signal.SIGKILL)
                proc.wait(timeout)
