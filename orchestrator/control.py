"""The orchestrator's Zenoh side: a router session for control and collection only.

It listens on one loopback endpoint (scouting off), watches the agents' alive and ready
liveliness tokens, declares the start token, and gathers progress and result messages.
It never subscribes to states: the rounds travel robot to robot. Keys and messages come
from agent/keys.py and agent/wire.py only.
"""

from __future__ import annotations

import json
import queue
import time
from collections import Counter
from typing import Any, NamedTuple

import zenoh

from agent import keys, wire
from agent.config import LEASE_MS
from agent.security import tls_settings
from agent.transport import KEEP_ALIVE, SHARED_MEMORY


def router_config(
    listen: str,
    lease_ms: int = LEASE_MS,
    tls: tuple[str, str, str] | None = None,
    acl: dict[str, Any] | None = None,
    max_sessions: int = 1000,
) -> zenoh.Config:
    """Router on ``listen``: multicast scouting off, no scouting delay, the run's lease
    (``--lease-ms``, the same as every agent's) with the agents' keep-alive; with ``tls``
    (CA, certificate, key) every link is mutual TLS, and ``acl`` is its access control
    (agent/security.py router_acl)."""
    conf = zenoh.Config()
    settings: list[tuple[str, object]] = [
        ("mode", "router"),
        ("listen/endpoints", [listen]),
        ("scouting/multicast/enabled", False),
        ("scouting/delay", 0),
        ("transport/link/tx/lease", lease_ms),
        ("transport/link/tx/keep_alive", KEEP_ALIVE),
        # one session per robot (zenoh's default cap is 1,000)
        ("transport/unicast/max_sessions", max(1000, max_sessions)),
        # no shared-memory transport (agent/transport.py SHARED_MEMORY says why)
        ("transport/shared_memory/enabled", SHARED_MEMORY),
    ]
    if tls is not None:
        settings += tls_settings(*tls)
    if acl is not None:
        settings.append(("access_control", acl))
    for key, value in settings:
        conf.insert_json5(key, json.dumps(value))
    return conf


class Snapshot(NamedTuple):
    """What `Control.snapshot` returns: copies, by robot id."""

    alive: set[str]  # robots whose alive token is up
    ready: set[str]  # ... whose ready token is up
    progress: dict[str, int]  # the last round each reported (--progress-every)
    results: dict[str, wire.Result]  # the result each published


class Control:
    """Router session of one run. Zenoh threads only enqueue what arrived; the caller's
    thread applies it to the state when it reads (`snapshot`, `seen_ready`). No Python lock
    is shared with the main thread, so a Ctrl-C (a KeyboardInterrupt anywhere in the main
    thread) can never leave one held and hang the zenoh threads and the close."""

    def __init__(
        self,
        run_id: str,
        listen: str,
        lease_ms: int = LEASE_MS,
        tls: tuple[str, str, str] | None = None,
        acl: dict[str, Any] | None = None,
        max_sessions: int = 1000,
    ) -> None:
        self.max_sessions = max_sessions
        self.run_id = run_id
        self.listen = listen
        self.lease_ms = lease_ms
        self.tls, self.acl = tls, acl
        self._inbox: queue.SimpleQueue[tuple[str, Any]] = queue.SimpleQueue()
        self.alive: set[str] = set()
        self.ready: set[str] = set()
        self.ever_ready: set[str] = set()
        self.progress: dict[str, int] = {}
        self.results: dict[str, wire.Result] = {}
        self.rejected: Counter[str] = Counter()
        self._session: Any = None
        self._handles: list[Any] = []
        self._start_token: Any = None

    def open(self) -> Control:
        """Open the router and subscribe. If anything fails half-way, the session is closed
        again: an open session's callback threads would keep the interpreter from exiting."""
        self._session = zenoh.open(
            router_config(self.listen, self.lease_ms, self.tls, self.acl, self.max_sessions)
        )
        run = self.run_id
        try:
            live = self._session.liveliness()
            self._handles.append(
                live.declare_subscriber(keys.everything(run), self._on_token, history=True)
            )
            for kind in ("progress", "result"):
                self._handles.append(
                    self._session.declare_subscriber(keys.all_of(run, kind), self._on_put)
                )
        except BaseException:
            self.close()
            raise
        return self

    @property
    def session(self) -> Any:
        """The open zenoh session (tests publish junk through it)."""
        return self._session

    def _on_token(self, sample: Any) -> None:
        parsed = keys.parse(self.run_id, str(sample.key_expr))
        if parsed is None or parsed[1] is None:
            return
        present = sample.kind == zenoh.SampleKind.PUT
        self._inbox.put(("token", (parsed[0], parsed[1], present)))

    def _on_put(self, sample: Any) -> None:
        key = str(sample.key_expr)
        try:
            msg = wire.decode(sample.payload.to_bytes(), run=self.run_id, key=key)
        except wire.WireError as exc:
            self._inbox.put(("rejected", exc.reason))
            return
        self._inbox.put(("msg", msg))

    def _apply(self) -> None:
        """Apply what the zenoh threads enqueued (caller's thread only)."""
        while True:
            try:
                what, data = self._inbox.get_nowait()
            except queue.Empty:
                return
            if what == "token":
                kind, robot, present = data
                target = self.alive if kind == "alive" else self.ready if kind == "ready" else None
                if target is not None:
                    (target.add if present else target.discard)(robot)
                if kind == "ready" and present:
                    self.ever_ready.add(robot)
            elif what == "rejected":
                self.rejected[data] += 1
            elif isinstance(data, wire.Progress):
                self.progress[data.sender] = max(data.round, self.progress.get(data.sender, -1))
            elif isinstance(data, wire.Result):
                self.results.setdefault(data.sender, data)

    def snapshot(self) -> Snapshot:
        """Copies of what the router has seen so far."""
        self._apply()
        return Snapshot(set(self.alive), set(self.ready), dict(self.progress), dict(self.results))

    def seen_alive(self) -> set[str]:
        """Robots whose alive token is up (their link to the router is)."""
        self._apply()
        return set(self.alive)

    def seen_ready(self) -> set[str]:
        """Robots whose ready token was ever seen."""
        self._apply()
        return set(self.ever_ready)

    def start(self) -> None:
        """Declare the start token: the team begins round 0."""
        if self._start_token is None:
            self._start_token = self._session.liveliness().declare_token(keys.start(self.run_id))

    def wait_changed(self, timeout: float) -> None:
        """Return once an update is queued or ``timeout`` seconds pass. It polls the queue
        (every 2 ms) instead of waiting on a threading.Event: a KeyboardInterrupt inside an
        Event's wait can leave its lock held, and the next zenoh callback would hang on it."""
        deadline = time.monotonic() + max(0.0, timeout)
        while self._inbox.empty():
            left = deadline - time.monotonic()
            if left <= 0:
                return
            time.sleep(min(0.002, left))

    def close(self) -> None:
        if self._session is None:
            return
        for h in [self._start_token, *self._handles]:
            try:
                if h is not None:
                    h.undeclare()
            except Exception:  # noqa: BLE001 - closing is best effort, the session goes anyway
                pass
        self._handles, self._start_token = [], None
        self._session.close()
        self._session = None

    def __enter__(self) -> Control:
        return self.open()

    def __exit__(self, *exc: object) -> None:
        self.close()
