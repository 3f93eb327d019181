"""A robot's Zenoh side: its declarations, the bounded queue its threads fill, its puts.

Zenoh's threads only enqueue what arrived (states through a bounded channel and the robot's
reader thread, tokens through a callback); the main thread (agent/runtime.py `Robot`) takes
the events off `Link.events` and does everything else, so the robot's state needs no locks.
Outgoing states go out at once, or, under a ``--delay`` fault, from a heap of (due, round,
payload) that the main thread flushes while it waits (`flush`).
"""

from __future__ import annotations

import heapq
import os
import queue
import sys
import threading
import time
from collections import deque
from typing import Any

import zenoh

from agent import faults, keys, wire
from agent.config import AgentConfig
from agent.rounds import Traffic
from agent.transport import one_line

STATE, LIVE = 0, 1  # the kinds of event on the queue: (kind, key, payload | token put)
CLOSE_TIMEOUT_S = 2.0
#: at most this many received states wait for the main thread; more are dropped and counted
#: (``overflow`` in the final record's ``dropped``): a flood cannot grow the robot's memory
MAX_QUEUED = 1024
#: ... and at most this many bytes of them (1,024 payloads of up to 64 KiB would be 64 MiB)
MAX_QUEUED_BYTES = 512 << 10
#: capacity of zenoh's channel from its receive threads to the robot's state reader. A sample
#: waiting there keeps its whole receive batch (up to 64 KiB) alive; zenoh's default channel
#: for a Python callback holds 256, and a flood filled it (+10-25 % RSS)
STATE_CHANNEL = 16
#: the states last put, kept to put again when a neighbour comes back (`resend`): one
#: round's and the one before, since the neighbour may still be a round behind me
RESEND = 2


class Link:
    """One robot's session, subscribers, tokens and publisher (see the module docstring)."""

    def __init__(self, cfg: AgentConfig, traffic: Traffic) -> None:
        self.cfg = cfg
        #: shared with the robot: ``received`` is counted by the main thread as it takes a
        #: state off the queue, so ``_bytes_in - traffic.bytes_in`` is what waits in it
        self.traffic = traffic
        self.events: queue.SimpleQueue[tuple[int, str, Any]] = queue.SimpleQueue()
        self.overflow = 0  # states dropped because MAX_QUEUED(_BYTES) were waiting
        self._bytes_in = 0  # bytes of states queued, ever: written by the reader thread only
        self.oversized = 0  # payloads over wire.MAX_MESSAGE_BYTES, dropped on arrival
        self.outbox: list[tuple[float, int, bytes]] = []  # heap of (due, round, state)
        self.recent: deque[bytes] = deque(maxlen=RESEND)  # the states last put, oldest first
        self._delay = faults.delay_function(cfg.delay_ms, cfg.delay_jitter_ms, cfg.seed, cfg.id)
        self.session: zenoh.Session | None = None
        self._state_pub: zenoh.Publisher | None = None
        self._declared: list[object] = []  # subscribers and tokens live as long as this list

    # -- zenoh threads: enqueue only -------------------------------------------------------

    def read_states(self, channel: Any) -> None:
        """The state reader thread: zenoh's bounded channel to `on_state`, until the
        subscriber is undeclared or the session closes (then ``recv`` raises)."""
        while True:
            try:
                sample = channel.recv()
            except Exception:  # noqa: BLE001 - zenoh's "channel is empty and closed"
                return
            try:
                self.on_state(sample)
            except Exception as exc:  # noqa: BLE001 - a bad sample must not leave me deaf
                print(f"gnn-agent: state reader: {one_line(exc)}", file=sys.stderr)

    def on_state(self, sample: zenoh.Sample) -> None:
        size = len(sample.payload)
        if size > wire.MAX_MESSAGE_BYTES:  # never copied or queued (the inbox would drop it)
            self.oversized += 1
            return
        queued = self._bytes_in - self.traffic.bytes_in
        if self.events.qsize() >= MAX_QUEUED or queued + size > MAX_QUEUED_BYTES:
            self.overflow += 1  # a flood: drop (counted), do not grow
            return
        self._bytes_in += size
        self.events.put((STATE, str(sample.key_expr), sample.payload.to_bytes()))

    def on_live(self, sample: zenoh.Sample) -> None:  # tokens are never dropped
        self.events.put((LIVE, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    # -- main thread -----------------------------------------------------------------------

    def join(self, session: zenoh.Session) -> None:
        """Declare my state publisher, the state and liveliness subscribers, then my
        ``alive`` token: whoever sees it can be sure my subscribers are matched."""
        cfg, run = self.cfg, self.cfg.run_id
        self.session = session
        reliability = {
            "reliable": zenoh.Reliability.RELIABLE,
            "best_effort": zenoh.Reliability.BEST_EFFORT,
        }[cfg.reliability]
        self._state_pub = session.declare_publisher(
            keys.state(run, cfg.id),
            congestion_control=zenoh.CongestionControl.BLOCK,
            express=True,
            reliability=reliability,
        )
        states = session.declare_subscriber(
            keys.all_of(run, "state"),
            zenoh.handlers.FifoChannel(STATE_CHANNEL),
            allowed_origin=zenoh.Locality.REMOTE,
        )
        threading.Thread(
            target=self.read_states, args=(states.handler,), name="states", daemon=True
        ).start()
        live = session.liveliness()
        self._declared += [
            states,
            live.declare_subscriber(keys.everything(run), self.on_live, history=True),
        ]
        self.token(keys.alive(run, cfg.id))

    def token(self, key: str) -> None:
        """Declare a liveliness token (``alive``, ``ready``, ``done``) for the session's life."""
        assert self.session is not None
        self._declared.append(self.session.liveliness().declare_token(key))

    def send(self, t: int, payload: bytes) -> None:
        """Put my message of round t, now or (a ``--delay`` fault) when it is due."""
        hold = self._delay(t)
        if hold > 0:
            heapq.heappush(self.outbox, (time.monotonic() + hold, t, payload))
        else:
            self._put_state(payload)

    def flush(self) -> float | None:
        """Put the delayed messages now due; when the next one is (None: none held)."""
        now = time.monotonic()
        while self.outbox and self.outbox[0][0] <= now and self._state_pub is not None:
            self._put_state(heapq.heappop(self.outbox)[2])
        return self.outbox[0][0] if self.outbox else None

    def resend(self) -> int:
        """Put the states last put once more (a neighbour is back: what I put while its link
        was down is lost, and it may be waiting for it); how many were put."""
        if self._state_pub is None:
            return 0
        for payload in self.recent:
            self._state_pub.put(payload)
            self.traffic.sent(len(payload))
        return len(self.recent)

    def _put_state(self, payload: bytes) -> None:
        if self._state_pub is not None:
            self._state_pub.put(payload)
            self.recent.append(payload)

    def put(self, key: str, msg: wire.Message) -> None:
        """Put ``msg`` on ``key`` (a progress or result message), if the session is open."""
        if self.session is not None:
            block = zenoh.CongestionControl.BLOCK
            self.session.put(key, wire.encode(msg), congestion_control=block)

    def close(self, code: int) -> None:
        """Close the session, or exit with ``code`` if zenoh fails or takes over CLOSE_TIMEOUT_S.

        Closing can block while zenoh re-dials a frozen (SIGSTOPped) neighbour: the kernel
        accepts the TCP connection, the handshake never answers, and close waits for it.
        The log is complete before this is called, so exiting is safe and the process never
        hangs.
        """
        session, self.session, self._state_pub = self.session, None, None
        self._declared.clear()
        if session is None:
            return
        watchdog = threading.Timer(CLOSE_TIMEOUT_S, os._exit, (code,))
        watchdog.daemon = True
        watchdog.start()
        try:
            session.close()
        except Exception:  # e.g. zenoh's own "close operation timed out": do not hang on it
            os._exit(code)
        finally:
            watchdog.cancel()
