"""One robot's life: join Zenoh, barrier on liveliness, T synchronous rounds, result, close.

Zenoh's threads only enqueue what arrived (states through a bounded channel and the
robot's reader thread, tokens through a callback); the main thread does everything else, so
the robot's state needs no locks. Phases (docs/protocol.md):

1. declare the state subscriber and the liveliness subscriber, then the ``alive`` token;
2. ready once every neighbour's ``alive`` token is visible: declare ``ready``;
3. wait for the ``start`` token (or, with ``--autostart``, every live neighbour's ``ready``);
4. round t: put h(t); wait until every live neighbour's h(t) is in or the deadline passes;
   h(t+1) = step(h(t), the neighbours' h(t) heard): for the GNN, update(sum of
   message(h_w(t)), h(t)); for the classical estimator, one power-iteration step
   (agent/algorithms.py, agent/classical.py);
4b. agreement (after the T model rounds, at most ``--agree-rounds`` K rounds, for models
   whose team estimate is a mean of per-robot readouts): round T+k: put every (robot,
   readout) pair I know, mine included; wait as in a model round (a neighbour whose final
   agreement message came in an earlier round is not waited for); keep the pairs I did
   not know. After the first round in which every live neighbour was heard, every message
   heard was "settled" (its sender's previous round had no late neighbour and heard only
   settled messages) and I learnt nothing new, I send my set once more, marked final, and
   stop: in a connected team
   without faults every robot then knows every readout (its ball stopped growing), after
   its eccentricity + 1 rounds, and the agreed estimate, to_estimate(mean of the readouts
   I know, summed in robot-id order), is the same on every robot, bit for bit;
5. declare ``done``; linger until every live neighbour is done too (bounded by the round
   timeout), so that my last state is never lost in my session's close;
6. put the result, write the final record, close the session (bounded: see `Robot._close`).

A neighbour whose alive token disappears once the rounds have begun is dead: it is not waited
for and its states are dropped (``dead``) until its token comes back (``revived``: a link that
was down, or so lossy that zenoh's lease expired on it, or a stall longer than the lease; a
killed robot never comes back). One that is alive but not heard by the deadline contributes a
zero message for that round and is logged as ``late``.
"""

from __future__ import annotations

import heapq
import os
import queue
import resource
import signal
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import zenoh

from agent import faults, keys, wire
from agent.algorithms import make_algorithm
from agent.config import AgentConfig
from agent.log import JsonLog
from agent.transport import one_line
from agent.weights import Weights

EXIT_DONE, EXIT_ERROR, EXIT_BAD_INPUT, EXIT_NOT_READY = 0, 1, 2, 3
_STATE, _LIVE = 0, 1
_SIGNALS = (signal.SIGTERM, signal.SIGINT)
CLOSE_TIMEOUT_S = 2.0
#: at most this many received states wait for the main thread; more are dropped and counted
#: (``overflow`` in the final record's ``dropped``): a flood cannot grow the robot's memory
MAX_QUEUED = 1024
#: ... and at most this many bytes of them (1,024 payloads of up to 64 KiB would be 64 MiB)
MAX_QUEUED_BYTES = 512 << 10
#: capacity of zenoh's channel from its receive threads to the robot's state reader. A sample
#: waiting there keeps its whole receive batch (up to 64 KiB) alive; zenoh's default channel
#: for a Python callback holds 256, and a flood filled it (+10-25 % RSS, session 7-8)
STATE_CHANNEL = 16


def watch_parent(pid: int, every_s: float = 0.25) -> threading.Thread:
    """A daemon thread that SIGTERMs this process once ``pid`` is no longer its parent (the
    orchestrator died, even by SIGKILL: the robot is re-parented); the SIGTERM handler then
    ends the run the usual way (final record, session closed)."""

    def watch() -> None:
        while os.getppid() == pid:
            time.sleep(every_s)
        os.kill(os.getpid(), signal.SIGTERM)

    thread = threading.Thread(target=watch, name="parent-watch", daemon=True)
    thread.start()
    return thread


class Traffic:
    """Messages and payload bytes on the state keys, sent and received: per round (taken by
    `round`) and in all (`totals`, with the median and largest message sent)."""

    def __init__(self) -> None:
        self.sizes_sent: list[int] = []
        self.msgs_in = self.bytes_in = 0
        self._mark = (0, 0, 0, 0)  # (msgs out, bytes out, msgs in, bytes in) at the last round
        self.bytes_out = 0

    def sent(self, size: int) -> None:
        self.sizes_sent.append(size)
        self.bytes_out += size

    def received(self, size: int) -> None:
        self.msgs_in += 1
        self.bytes_in += size

    def _now(self) -> tuple[int, int, int, int]:
        return (len(self.sizes_sent), self.bytes_out, self.msgs_in, self.bytes_in)

    def round(self) -> dict[str, int]:
        """What crossed the wire since the last call: the round record's ``traffic``."""
        now, mark = self._now(), self._mark
        self._mark = now
        names = ("sent_msgs", "sent_bytes", "recv_msgs", "recv_bytes")
        return {k: a - b for k, a, b in zip(names, now, mark, strict=True)}

    def totals(self) -> dict[str, Any]:
        """The final record's ``traffic``."""
        sizes = sorted(self.sizes_sent)
        return {
            "sent_msgs": len(sizes),
            "sent_bytes": self.bytes_out,
            "recv_msgs": self.msgs_in,
            "recv_bytes": self.bytes_in,
            "msg_bytes_median": float(np.median(sizes)) if sizes else None,
            "msg_bytes_max": sizes[-1] if sizes else None,
        }


class Terminated(BaseException):
    """Raised in the main thread by SIGTERM or SIGINT (once), so the session gets closed."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


class Robot:
    """A robot with its config, model and log; `run` returns the process exit status."""

    def __init__(
        self, cfg: AgentConfig, weights: Weights | None, log: JsonLog, zconf: zenoh.Config
    ) -> None:
        """``weights``: the loaded weights file for ``--estimator gnn``, None for classical."""
        self.cfg, self.log, self.zconf = cfg, log, zconf
        self.algo = make_algorithm(cfg, weights)  # agent/algorithms.py
        self.steps = self.algo.steps
        self.readout = self.algo.readout
        self.neighbors = frozenset(cfg.neighbors)
        # agreement: for algorithms whose team estimate is a mean of per-robot readouts
        self.agree_rounds = cfg.agree_rounds if self.algo.agreeable else 0
        self.known: dict[str, float] = {}  # readouts learnt in the agreement, by robot
        self.known_degrees: dict[str, int] = {}  # ... and those robots' degrees
        self.envelope = self.algo.envelope
        self.inbox = wire.Inbox(
            run=cfg.run_id,
            neighbors=self.neighbors,
            hidden_size=self.algo.hidden_size,
            steps=self.steps,
            drop=faults.drop_predicate(cfg.drop, cfg.seed, cfg.id),
            agree_rounds=self.agree_rounds,
            hops=weights is not None and weights.config.uses_hops,
            flood=self.algo.name == "flood",
        )
        self.events: queue.SimpleQueue[tuple[int, str, Any]] = queue.SimpleQueue()
        self.overflow = 0  # states dropped because MAX_QUEUED(_BYTES) were waiting
        self._bytes_in = 0  # bytes of states queued, ever: written by the reader thread only
        self.oversized = 0  # payloads over wire.MAX_MESSAGE_BYTES, dropped on arrival
        #: what crossed the wire on the state keys: messages and payload bytes, sent and
        #: received (every arrival the main thread took off the queue, before the inbox's
        #: checks; written by the main thread only, so ``_bytes_in - traffic.bytes_in`` is
        #: what waits in the queue)
        self.traffic = Traffic()
        self.alive: set[str] = set()
        self.ready: set[str] = set()
        self.done: set[str] = set()
        self.started = False
        self.going = False  # rounds have begun
        self.outbox: list[tuple[float, int, bytes]] = []  # heap of (due, round, state)
        self._delay = faults.delay_function(cfg.delay_ms, cfg.delay_jitter_ms, cfg.seed, cfg.id)
        self.h = self.algo.start(cfg)
        #: a neighbour whose ``done`` token is up is not waited for: only for an algorithm
        #: that stops early, once its last messages carry nothing (agent/flood.py); the
        #: token can overtake a neighbour's last message, which would lose an agreement's
        self._done_ends = self.algo.stops_early
        if self._done_ends:
            self.algo.finished = self.done  # the same set: the done tokens seen
        self.random_input = self.algo.random_input
        self.rounds_completed = 0
        self.status = "error"
        self._terminating = False
        self._t0 = self._t_rounds = time.monotonic()
        self._counted: Counter[str] = Counter()  # drops already in a round record
        self._injected_logged = 0  # injected drops already in a round record
        self._session: zenoh.Session | None = None
        self._state_pub: zenoh.Publisher | None = None
        self._declared: list[object] = []  # subscribers and tokens live as long as this list

    # -- zenoh threads: enqueue only -------------------------------------------------------

    def _read_states(self, channel: Any) -> None:
        """The state reader thread: zenoh's bounded channel to ``_on_state``, until the
        subscriber is undeclared or the session closes (then ``recv`` raises)."""
        while True:
            try:
                sample = channel.recv()
            except Exception:  # noqa: BLE001 - zenoh's "channel is empty and closed"
                return
            try:
                self._on_state(sample)
            except Exception as exc:  # noqa: BLE001 - a bad sample must not leave me deaf
                print(f"gnn-agent: state reader: {one_line(exc)}", file=sys.stderr)

    def _on_state(self, sample: zenoh.Sample) -> None:
        size = len(sample.payload)
        if size > wire.MAX_MESSAGE_BYTES:  # never copied or queued (the inbox would drop it)
            self.oversized += 1
            return
        queued = self._bytes_in - self.traffic.bytes_in
        if self.events.qsize() >= MAX_QUEUED or queued + size > MAX_QUEUED_BYTES:
            self.overflow += 1  # a flood: drop (counted), do not grow
            return
        self._bytes_in += size
        self.events.put((_STATE, str(sample.key_expr), sample.payload.to_bytes()))

    def _on_live(self, sample: zenoh.Sample) -> None:  # tokens are never dropped
        self.events.put((_LIVE, str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT))

    # -- main thread -----------------------------------------------------------------------

    def _on_signal(self, signum: int, frame: object) -> None:
        if not self._terminating:  # a second signal must not break the cleanup of the first
            self._terminating = True
            raise Terminated(signum)

    def run(self) -> int:
        """Live the whole run; every path closes the session and writes a final record."""
        cfg = self.cfg
        # signals wait until the session is held, so no path leaves it open (blocked before
        # the first record: from here on every path ends with a final record)
        signal.pthread_sigmask(signal.SIG_BLOCK, _SIGNALS)
        previous = {s: signal.signal(s, self._on_signal) for s in _SIGNALS}
        self.log.write(
            {
                "type": "start",
                "robot": cfg.id,
                "run": cfg.run_id,
                "neighbors": sorted(self.neighbors),
                "estimator": self.algo.name,
                "weights": cfg.weights or None,
                "readout": self.readout,
                "steps": self.steps,
                "hidden_size": self.algo.hidden_size,
                "seed": cfg.seed,
                "team_size": cfg.team_size,
                "random_input": None if self.random_input is None else self.random_input.tolist(),
                "agree_rounds": self.agree_rounds,
            }
        )
        self._check_envelope()
        code, error = EXIT_ERROR, None
        session: zenoh.Session | None = None
        if cfg.parent_pid is not None:  # after the handlers: its SIGTERM ends the run cleanly
            watch_parent(cfg.parent_pid)
        try:
            self._t0 = time.monotonic()
            session = self._session = zenoh.open(self.zconf)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
            try:
                code = self._live(session)
            except Terminated as exc:
                self.status, code = "terminated", 128 + exc.signum
            self._publish_result()
        except Terminated as exc:
            self.status, code = "terminated", 128 + exc.signum
        except Exception as exc:
            self.status, error = "error", f"{exc.__class__.__name__}: {one_line(exc)}"
        finally:
            self._terminating = True  # from here on a signal must not cut the cleanup short
            signal.pthread_sigmask(signal.SIG_UNBLOCK, _SIGNALS)
            self._final(code, error)  # before closing: the log is complete whatever close does
            if session is not None:
                self._close(session, code)
            for s, handler in previous.items():
                signal.signal(s, handler)
        return code

    def _close(self, session: zenoh.Session, code: int) -> None:
        """Close the session, or exit with ``code`` if zenoh fails or takes over CLOSE_TIMEOUT_S.

        Closing can block while zenoh re-dials a frozen (SIGSTOPped) neighbour: the kernel
        accepts the TCP connection, the handshake never answers, and close waits for it.
        The log is already complete, so exiting is safe and the process never hangs.
        """
        self._session = self._state_pub = None
        self._declared.clear()
        watchdog = threading.Timer(CLOSE_TIMEOUT_S, os._exit, (code,))
        watchdog.daemon = True
        watchdog.start()
        try:
            session.close()
        except Exception:  # e.g. zenoh's own "close operation timed out": do not hang on it
            os._exit(code)
        finally:
            watchdog.cancel()

    def _live(self, session: zenoh.Session) -> int:
        cfg, run = self.cfg, self.cfg.run_id
        t_join = time.monotonic()
        live = session.liveliness()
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
            target=self._read_states, args=(states.handler,), name="states", daemon=True
        ).start()
        self._declared += [
            states,
            live.declare_subscriber(keys.everything(run), self._on_live, history=True),
        ]
        # the token last: whoever sees it can be sure my subscribers are matched
        self._declared.append(live.declare_token(keys.alive(run, cfg.id)))
        self.log.write({"type": "joined", "zid": str(session.zid()), "open_ms": self._ms(self._t0)})
        if not self._wait(lambda: self.neighbors <= self.alive, t_join + cfg.ready_timeout_s):
            self.status = "not_ready"
            return EXIT_NOT_READY
        self._declared.append(live.declare_token(keys.ready(run, cfg.id)))
        t_ready = time.monotonic()
        self.log.write({"type": "ready", "waited_ms": 1e3 * (t_ready - t_join)})
        if not self._wait(self._may_start, t_ready + cfg.ready_timeout_s):
            self.status = "no_start"
            return EXIT_NOT_READY
        self.log.write({"type": "go", "by": "start" if self.started else "autostart"})
        self.going = True
        for n in self.neighbors - self.alive:  # gone between ready and go
            self.inbox.mark_dead(n)
        self._rounds()
        self.status = "done"
        self._linger(live)
        return EXIT_DONE

    @staticmethod
    def _ms(since: float) -> float:
        return 1e3 * (time.monotonic() - since)

    def _may_start(self) -> bool:
        if self.started:
            return True
        return self.cfg.autostart and all(n in self.ready for n in self.neighbors & self.alive)

    def _handle(self, event: tuple[int, str, Any]) -> None:
        kind, key, data = event
        if kind == _STATE:
            self.traffic.received(len(data))
            self.inbox.offer(key, data)
            return
        parsed = keys.parse(self.cfg.run_id, key)
        if parsed is None:
            return
        what, robot = parsed
        if what == keys.START:
            self.started = self.started or bool(data)
        elif robot in self.neighbors and what in ("alive", "ready", "done"):
            members = {"alive": self.alive, "ready": self.ready, "done": self.done}[what]
            if data:
                if what == "alive" and robot in self.inbox.dead:
                    # its token is back: it was cut off (a link down or lossy longer than
                    # the lease, a stall), not killed; its states count again from now on
                    self.inbox.revive(robot)
                    self.log.write({"type": "revived", "robot": robot, "round": self.inbox.round})
                members.add(robot)
            else:
                members.discard(robot)
                if what == "alive" and self.going:
                    self.inbox.mark_dead(robot)

    def _wait(self, done: Callable[[], bool], deadline: float) -> bool:
        """Handle events until ``done()`` or the deadline; True when done."""
        while True:
            self._flush_outbox()
            if done():
                return True
            now = time.monotonic()
            if now >= deadline:
                return False
            timeout = deadline - now
            if self.outbox:
                timeout = min(timeout, max(0.0, self.outbox[0][0] - now))
            try:
                self._handle(self.events.get(timeout=timeout))
            except queue.Empty:
                continue
            while not self.events.empty():
                self._handle(self.events.get_nowait())

    def _flush_outbox(self) -> None:
        now = time.monotonic()
        while self.outbox and self.outbox[0][0] <= now and self._state_pub is not None:
            self._state_pub.put(heapq.heappop(self.outbox)[2])

    def _exchange(self, t: int, payload: bytes) -> tuple[dict[str, Any], float]:
        """One synchronous round: send ``payload``, wait for the neighbours' messages of
        round t (or the deadline); returns what arrived, by sender, and the round's start."""
        cfg = self.cfg
        period, timeout = cfg.period_ms / 1e3, cfg.round_timeout_ms / 1e3
        if period:
            self._wait(lambda: False, self._t_rounds + t * period)
        self._fault_hooks(t)
        begin = time.monotonic()
        deadline = begin + timeout
        if period:
            deadline = min(deadline, self._t_rounds + (t + 1) * period)
        self.inbox.advance(t)
        if cfg.progress_every and t % cfg.progress_every == 0:
            self._put(keys.progress(cfg.run_id, cfg.id), wire.Progress(cfg.run_id, cfg.id, t))
        self._send(t, payload)
        got = self.inbox.states(t)
        self._wait(self._heard_all(got), deadline)
        return got, begin

    def _round_record(self, kind: str, t: int, got: dict[str, Any], begin: float) -> dict:
        # a neighbour that sent its final agreement message earlier is not missing
        silent = sorted(
            n
            for n in self.neighbors - set(got)
            if not self.inbox.finished_before(n, t) and not (self._done_ends and n in self.done)
        )
        dropped = self.inbox.discarded(t)  # arrived, dropped by a fault: not late
        record: dict[str, Any] = {
            "type": kind,
            "round": t,
            "duration_ms": 1e3 * (time.monotonic() - begin),
            "heard": sorted(got),
            "missing": silent,
            "late": [n for n in silent if n in self.alive and n not in dropped],
            "dead": [n for n in silent if n not in self.alive],
            "dropped": dict(self.inbox.dropped - self._counted),
        }
        if len(self.inbox.injected) > self._injected_logged:  # which fault dropped what
            record["injected"] = [list(x) for x in self.inbox.injected[self._injected_logged :]]
            self._injected_logged = len(self.inbox.injected)
        self._counted = Counter(self.inbox.dropped)
        record["traffic"] = self.traffic.round()
        return record

    def _rounds(self) -> None:
        cfg = self.cfg
        self._t_rounds = time.monotonic()
        self._counted = Counter()  # drops already in a round record
        ball = self.algo.ball  # agent/hops.py: my ball goes with my state (hop models)
        algo = self.algo
        for t in range(self.steps):
            payload = wire.encode(algo.message(cfg.run_id, cfg.id, t, self.h))
            got, begin = self._exchange(t, payload)
            c0 = time.perf_counter()
            absent = [n for n in self.neighbors - set(got) if n in self.alive]
            gone = [n for n in self.neighbors if n not in self.alive]
            self.h = algo.step(self.h, got, absent, gone, t)
            if ball is not None:
                ball.hear(self.inbox.balls(t))  # stored with the states in `got`
            compute_ms = 1e3 * (time.perf_counter() - c0)
            self.rounds_completed = t + 1
            record = self._round_record("round", t, got, begin)
            record["compute_ms"] = compute_ms
            estimate = algo.round_estimate(t, self.h)
            if estimate is not None:
                record["estimate"] = estimate
            record.update(algo.round_extra())
            quiet = algo.quiet()
            if quiet:
                record["final"] = True
            self.log.write(record)
            if quiet:  # the flood: exact and nothing left to tell (agent/flood.py)
                if t + 1 < self.steps:
                    final = algo.message(cfg.run_id, cfg.id, t + 1, self.h, final=True)
                    self._send(t + 1, wire.encode(final))
                break
        self._agreement()
        self.inbox.closed = True
        # delayed states still held must go out: a neighbour may be waiting for them
        held = (cfg.delay_ms.ms if cfg.delay_ms else 0.0) + cfg.delay_jitter_ms
        self._wait(lambda: not self.outbox, time.monotonic() + held / 1e3 + 1.0)

    def _agreement(self) -> None:
        """Flood (robot, readout) pairs until a full round teaches me nothing (module doc)."""
        if not self.agree_rounds:
            return
        cfg = self.cfg
        self.known = {cfg.id: float(self.algo.agree_value(self.h))}
        self.known_degrees = {cfg.id: len(self.neighbors)}
        settled = True
        for k in range(self.agree_rounds):
            t = self.steps + k
            msg = wire.Agree(
                cfg.run_id, cfg.id, t, dict(self.known), settled=settled,
                degrees=dict(self.known_degrees),
            )  # fmt: skip
            got, begin = self._exchange(t, wire.encode(msg))
            before = len(self.known)
            heard = [(got[s].values, got[s].degrees) for s in sorted(got)]
            for values, degrees in [*heard, self.inbox.take_late()]:
                # what I knew stays, and the first sender (in id order) of a new one wins;
                # the late values come last (a neighbour catching up). Set operations, not a
                # Python loop over every pair: a message carries up to a team's worth
                fresh = values.keys() - self.known.keys()
                if fresh:
                    self.known.update({robot: values[robot] for robot in fresh})
                    self.known_degrees.update({r: int(degrees.get(r, 0)) for r in fresh})
            self.rounds_completed = t + 1
            record = self._round_record("agree", t, got, begin)
            record["known"] = len(self.known)
            record["agreed"] = self.agreed()
            settled = not record["late"] and all(m.settled for m in got.values())
            quiet = settled and len(self.known) == before
            record["settled"] = settled
            record["final"] = quiet
            self.log.write(record)
            if quiet:
                final = wire.Agree(
                    cfg.run_id, cfg.id, t + 1, dict(self.known), final=True,
                    degrees=dict(self.known_degrees),
                )  # fmt: skip
                if t + 1 < self.steps + self.agree_rounds:
                    self._send(t + 1, wire.encode(final))
                break

    def agreed(self) -> float | None:
        """The team estimate agreed so far: to_estimate(mean of the readouts I know)."""
        if not self.known:
            return None
        # summed in robot-id order, so every robot that knows the same readouts gets the
        # same bits
        mean = float(np.mean([self.known[r] for r in sorted(self.known)]))
        return float(self.algo.to_estimate(mean))

    def _check_envelope(self) -> None:
        """Log (and keep going) when my own degree is outside what the model was trained on."""
        env, degree = self.envelope, len(self.neighbors)
        if env is not None and not env["degree"][0] <= degree <= env["degree"][1]:
            self.log.write(
                {
                    "type": "envelope",
                    "warning": f"my degree {degree} is outside the model's training range "
                    f"{env['degree'][0]}..{env['degree'][1]}: my estimate may be far off",
                    "degree": degree,
                    "trained_degree": env["degree"],
                }
            )

    def _linger(self, live: Any) -> None:
        """Stay until every live neighbour has finished its last round (or the timeout).

        A neighbour may still be waiting for my last state; closing at once can lose that
        put or let my token's removal overtake it, and the neighbour would count me dead.
        """
        self._declared.append(live.declare_token(keys.done(self.cfg.run_id, self.cfg.id)))
        deadline = time.monotonic() + self.cfg.round_timeout_ms / 1e3
        self._wait(
            lambda: all(n in self.done or n not in self.alive for n in self.neighbors), deadline
        )

    def _heard_all(self, got: dict[str, Any]) -> Callable[[], bool]:
        """Round condition: every neighbour is heard (or its state was dropped by an injected
        fault), no longer alive, or finished its agreement in an earlier round."""
        t = self.inbox.round
        dropped = self.inbox.discarded(t)
        return lambda: all(
            n in got
            or n in dropped
            or n not in self.alive
            or (self._done_ends and n in self.done)
            or self.inbox.finished_before(n, t)
            for n in self.neighbors
        )

    def _fault_hooks(self, t: int) -> None:
        cfg = self.cfg
        if cfg.exit_at_round == t:
            # die once every live neighbour has moved on to round t (its state for t is in),
            # so my state of round t - 1 counted wherever it could: a SIGKILL right after a
            # put can lose it in zenoh's send queue, which no rerun would repeat (bounded by
            # the round timeout)
            moved = self.inbox.states(t)
            self._wait(
                lambda: all(n in moved or n not in self.alive for n in self.neighbors),
                time.monotonic() + cfg.round_timeout_ms / 1e3,
            )
            self.log.write({"type": "fault", "round": t, "fault": "exit"})
            faults.kill_self()
        if cfg.stop_at_round == t:
            self.log.write({"type": "fault", "round": t, "fault": "stop"})
            stopped = time.monotonic()
            faults.stop_self()
            self.log.write(
                {
                    "type": "fault",
                    "round": t,
                    "fault": "resume",
                    "stalled_ms": 1e3 * (time.monotonic() - stopped),
                }
            )

    def _send(self, t: int, payload: bytes) -> None:
        self.traffic.sent(len(payload))
        hold = self._delay(t)
        if hold > 0:
            heapq.heappush(self.outbox, (time.monotonic() + hold, t, payload))
        elif self._state_pub is not None:
            self._state_pub.put(payload)

    def _put(self, key: str, msg: wire.Message) -> None:
        if self._session is not None:
            block = zenoh.CongestionControl.BLOCK
            self._session.put(key, wire.encode(msg), congestion_control=block)

    def _estimate(self) -> float | None:
        if self.status != "done" or self.readout != "local":
            return None
        return self.algo.estimate_local(self.h)

    def _publish_result(self) -> None:
        """Best effort: the log's final record is the authoritative copy."""
        cfg = self.cfg
        result = wire.Result(
            cfg.run_id,
            cfg.id,
            self.status,
            self.rounds_completed,
            self._estimate(),
            self.readout,
            self.h,
            self.agreed() if self.status == "done" else None,
            len(self.known),
        )
        try:
            self._put(keys.result(cfg.run_id, cfg.id), result)
        except Exception:  # never let a failing put hide the real outcome
            pass

    def _dropped_total(self) -> dict[str, int]:
        """The inbox's drops and those made on arrival (oversized, overflow), by reason."""
        total = Counter(self.inbox.dropped)
        total["oversized"] += self.oversized
        total["overflow"] += self.overflow
        return {k: v for k, v in total.items() if v}

    def _final(self, code: int, error: str | None) -> None:
        record: dict[str, Any] = {
            "type": "final",
            "status": self.status,
            "estimate": self._estimate(),
            "readout": self.readout,
            "rounds_completed": self.rounds_completed,
            "agreed": self.agreed() if self.status == "done" else None,
            "agreed_over": len(self.known),
            "dropped": self._dropped_total(),
            "state": [float(x) for x in self.h],
            "exit_code": code,
            "max_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
        }
        if self.algo.ball is not None:  # ball sizes |B(1)|..|B(t)| (agent/hops.py)
            record["hops"] = list(self.algo.ball.sizes)
        record["traffic"] = self.traffic.totals()
        if self.going:
            record.update(self.algo.final_extra())
        if self.status == "done":  # error bars (agent/interval.py): none without a calibration
            degrees, mine = self.known_degrees, record["agreed"]
            local = self.algo.interval_local(self.h, degrees) if self.readout == "local" else None
            agreed = None if mine is None else self.algo.interval_agreed(mine, degrees)
            record["interval"] = None if local is None else list(local)
            record["agreed_interval"] = None if agreed is None else list(agreed)
        if not self.going:  # ended before the rounds: whose tokens it was still waiting for
            record["unseen"] = sorted(self.neighbors - self.alive)
            record["not_ready"] = sorted(
                n for n in self.neighbors & self.alive if n not in self.ready
            )
        if error is not None:
            record["error"] = error
        self.log.write(record)
        self.log.close()
