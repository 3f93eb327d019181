"""One robot's life: join Zenoh, barrier on liveliness, T synchronous rounds, result, close.

`Robot` is the shell: the phases, the waits, the fault hooks and the log. Its zenoh side
(declarations, the queue zenoh's threads fill, puts) is agent/link.py `Link`; what a round and
the agreement decide from the messages heard is agent/rounds.py (pure: no zenoh, no clock).
The main thread does everything but enqueueing, so the robot's state needs no locks.
Phases (docs/protocol.md):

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
6. put the result, write the final record, close the session (bounded: see `Link.close`).

A neighbour whose alive token disappears once the rounds have begun is dead: it is not waited
for and its states are dropped (``dead``) until its token comes back (``revived``: a link that
was down, or so lossy that zenoh's lease expired on it, or a stall longer than the lease; a
killed robot never comes back): it gets my last two states again (`Link.resend`), since what
I put while it was cut off is lost. One that is alive but not heard by the deadline contributes a
zero message for that round and is logged as ``late``.
"""

from __future__ import annotations

import os
import queue
import resource
import signal
import threading
import time
from collections.abc import Callable
from typing import Any

import zenoh

from agent import faults, keys, wire
from agent.algorithms import make_algorithm
from agent.config import AgentConfig
from agent.link import STATE, Link
from agent.log import JsonLog
from agent.rounds import (
    Agreement,
    ModelRounds,
    RoundRecords,
    Tokens,
    Traffic,
    dropped_total,
    envelope_record,
    final_fields,
    heard_all,
    start_record,
)
from agent.transport import one_line
from agent.weights import Weights

EXIT_DONE, EXIT_ERROR, EXIT_BAD_INPUT, EXIT_NOT_READY = 0, 1, 2, 3
_SIGNALS = (signal.SIGTERM, signal.SIGINT)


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
        self.agreement: Agreement | None = None  # made once the model rounds are over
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
        self.records = RoundRecords(self.neighbors, self.inbox)
        #: what crossed the wire on the state keys: messages and payload bytes, sent and
        #: received (every arrival the main thread took off the queue, before the inbox's
        #: checks)
        self.traffic = Traffic()
        self.link = Link(cfg, self.traffic)  # agent/link.py: the zenoh side
        self.tokens = Tokens(cfg.run_id, self.neighbors, self.inbox)
        self.alive, self.ready, self.done = self.tokens.alive, self.tokens.ready, self.tokens.done
        self.model = ModelRounds(self.algo, cfg)  # agent/rounds.py: h(0) on
        #: a neighbour whose ``done`` token is up is not waited for: only for an algorithm
        #: that stops early, once its last messages carry nothing (agent/flood.py); the
        #: token can overtake a neighbour's last message, which would lose an agreement's
        self._done_ends = self.algo.stops_early
        if self._done_ends:
            self.algo.finished = self.done  # the same set: the done tokens seen
        self.rounds_completed = 0
        self.status = "error"
        self._terminating = False
        self._t0 = self._t_rounds = time.monotonic()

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
        self.log.write(start_record(cfg, self.algo, self.agree_rounds))
        envelope = envelope_record(self.algo.envelope, len(self.neighbors))
        if envelope is not None:  # my degree is outside what the model was trained on
            self.log.write(envelope)
        code, error = EXIT_ERROR, None
        session: zenoh.Session | None = None
        if cfg.parent_pid is not None:  # after the handlers: its SIGTERM ends the run cleanly
            watch_parent(cfg.parent_pid)
        try:
            self._t0 = time.monotonic()
            session = self.link.session = zenoh.open(self.zconf)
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
            self.link.close(code)
            for s, handler in previous.items():
                signal.signal(s, handler)
        return code

    def _live(self, session: zenoh.Session) -> int:
        cfg, run = self.cfg, self.cfg.run_id
        t_join = time.monotonic()
        self.link.join(session)
        open_ms = 1e3 * (time.monotonic() - self._t0)
        self.log.write({"type": "joined", "zid": str(session.zid()), "open_ms": open_ms})
        if not self._wait(lambda: self.neighbors <= self.alive, t_join + cfg.ready_timeout_s):
            self.status = "not_ready"
            return EXIT_NOT_READY
        self.link.token(keys.ready(run, cfg.id))
        t_ready = time.monotonic()
        self.log.write({"type": "ready", "waited_ms": 1e3 * (t_ready - t_join)})
        may_start = lambda: self.tokens.may_start(cfg.autostart)  # noqa: E731
        if not self._wait(may_start, t_ready + cfg.ready_timeout_s):
            self.status = "no_start"
            return EXIT_NOT_READY
        self.log.write({"type": "go", "by": "start" if self.tokens.started else "autostart"})
        self.tokens.go()
        self._rounds()
        self.status = "done"
        self._linger()
        return EXIT_DONE

    def _handle(self, event: tuple[int, str, Any]) -> None:
        kind, key, data = event
        if kind == STATE:
            self.traffic.received(len(data))
            self.inbox.offer(key, data)
            return
        if (record := self.tokens.seen(key, bool(data))) is not None:  # a neighbour revived:
            record["resent"] = self.link.resend()  # what I put while it was cut off is lost
            self.log.write(record)

    def _wait(self, done: Callable[[], bool], deadline: float) -> bool:
        """Handle events until ``done()`` or the deadline; True when done."""
        events = self.link.events
        while True:
            due = self.link.flush()
            if done():
                return True
            now = time.monotonic()
            if now >= deadline:
                return False
            timeout = deadline - now if due is None else min(deadline, max(now, due)) - now
            try:
                self._handle(events.get(timeout=timeout))
            except queue.Empty:
                continue
            while not events.empty():
                self._handle(events.get_nowait())

    def _exchange(self, t: int, payload: bytes) -> tuple[dict[str, Any], float]:
        """One synchronous round: send ``payload``, wait for the neighbours' messages of
        round t (or the deadline); returns what arrived, by sender, and the round's start."""
        cfg, timeout = self.cfg, self.cfg.round_timeout_ms / 1e3
        period = 0.0 if cfg.lockstep else cfg.period_ms / 1e3  # lockstep: P is dt, not a clock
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

    def _finished(self, n: str, t: int) -> bool:
        """Neighbour n is not waited for in round t: its final agreement message came in an
        earlier round, or (an algorithm that stops early) its ``done`` token is up."""
        return self.inbox.finished_before(n, t) or (self._done_ends and n in self.done)

    def _round_record(self, kind: str, t: int, got: dict[str, Any], begin: float) -> dict:
        duration_ms = 1e3 * (time.monotonic() - begin)
        record = self.records.fields(kind, t, got, self.alive, self._finished, duration_ms)
        record["traffic"] = self.traffic.round()
        return record

    def _rounds(self) -> None:
        """The model rounds (agent/rounds.py `ModelRounds`), the agreement, then the delayed
        states still held."""
        cfg, model = self.cfg, self.model
        self._t_rounds = time.monotonic()
        for t in range(self.steps):
            got, begin = self._exchange(t, wire.encode(model.message(t)))
            c0 = time.perf_counter()
            model.step(t, got, self.alive, self.inbox.balls(t))  # balls came with `got`
            compute_ms = 1e3 * (time.perf_counter() - c0)
            self.rounds_completed = t + 1
            record = self._round_record("round", t, got, begin)
            record["compute_ms"] = compute_ms
            record.update(model.fields(t))
            self.log.write(record)
            if model.quiet():  # the flood: exact and nothing left to tell (agent/flood.py)
                if t + 1 < self.steps:
                    self._send(t + 1, wire.encode(model.message(t + 1, final=True)))
                break
        self._agreement()
        self.inbox.closed = True
        # delayed states still held must go out: a neighbour may be waiting for them
        held = (cfg.delay_ms.ms if cfg.delay_ms else 0.0) + cfg.delay_jitter_ms
        self._wait(lambda: not self.link.outbox, time.monotonic() + held / 1e3 + 1.0)

    def _agreement(self) -> None:
        """Flood (robot, readout) pairs until a full round teaches me nothing (module doc,
        agent/rounds.py `Agreement`)."""
        if not self.agree_rounds:
            return
        algo, h = self.algo, self.model.h
        agree = self.agreement = Agreement(
            self.cfg.id, algo.agree_value(h), len(self.neighbors), algo.to_estimate
        )
        last = self.steps + self.agree_rounds
        for t in range(self.steps, last):
            got, begin = self._exchange(t, wire.encode(agree.message(self.cfg.run_id, t)))
            self.rounds_completed = t + 1
            record = self._round_record("agree", t, got, begin)
            record.update(agree.step(got, self.inbox.take_late(), bool(record["late"])))
            self.log.write(record)
            if agree.done:
                if t + 1 < last:
                    self._send(t + 1, wire.encode(agree.message(self.cfg.run_id, t + 1)))
                break

    def _linger(self) -> None:
        """Stay until every live neighbour has finished its last round (or the timeout).

        A neighbour may still be waiting for my last state; closing at once can lose that
        put or let my token's removal overtake it, and the neighbour would count me dead.
        """
        self.link.token(keys.done(self.cfg.run_id, self.cfg.id))
        deadline = time.monotonic() + self.cfg.round_timeout_ms / 1e3
        self._wait(
            lambda: all(n in self.done or n not in self.alive for n in self.neighbors), deadline
        )

    def _waits_for(self) -> frozenset[str]:
        """Who a round waits for: every neighbour (a robot that acts: those in reach)."""
        return self.neighbors

    def _heard_all(self, got: dict[str, Any]) -> Callable[[], bool]:
        """This round's wait condition (agent/rounds.py `heard_all`)."""
        t = self.inbox.round
        dropped, waited = self.inbox.discarded(t), self._waits_for()
        return lambda: heard_all(t, waited, got, dropped, self.alive, self._finished)

    def _fault_hooks(self, t: int) -> None:
        cfg = self.cfg
        if cfg.exit_at_round == t:
            # die once every live neighbour has moved on to round t (its state for t is in),
            # so my state of round t - 1 counted wherever it could: a SIGKILL right after a
            # put can lose it in zenoh's send queue, which no rerun would repeat (bounded by
            # the round timeout)
            moved, waited = self.inbox.states(t), self._waits_for()
            self._wait(
                lambda: all(n in moved or n not in self.alive for n in waited),
                time.monotonic() + cfg.round_timeout_ms / 1e3,
            )
            self.log.write({"type": "fault", "round": t, "fault": "exit"})
            faults.kill_self()
        if cfg.stop_at_round == t:
            self.log.write({"type": "fault", "round": t, "fault": "stop"})
            stopped = time.monotonic()
            faults.stop_self()
            stalled_ms = 1e3 * (time.monotonic() - stopped)
            self.log.write(
                {"type": "fault", "round": t, "fault": "resume", "stalled_ms": stalled_ms}
            )

    def _send(self, t: int, payload: bytes) -> None:
        self.traffic.sent(len(payload))
        self.link.send(t, payload)

    def _put(self, key: str, msg: wire.Message) -> None:
        self.link.put(key, msg)

    def _publish_result(self) -> None:
        """Best effort: the log's final record is the authoritative copy."""
        cfg, f = self.cfg, self._fields()
        result = wire.Result(
            cfg.run_id, cfg.id, self.status, self.rounds_completed, f["estimate"],
            self.readout, self.model.h, f["agreed"], f["agreed_over"],
        )  # fmt: skip
        try:
            self._put(keys.result(cfg.run_id, cfg.id), result)
        except Exception:  # never let a failing put hide the real outcome
            pass

    def _fields(self) -> dict[str, Any]:
        h, going = self.model.h, self.tokens.going
        return final_fields(self.algo, h, self.status, self.agreement, going, self.cfg.team_size)

    def _final(self, code: int, error: str | None) -> None:
        record: dict[str, Any] = {
            "type": "final",
            "status": self.status,
            "rounds_completed": self.rounds_completed,
            **self._fields(),
            "dropped": dropped_total(self.inbox.dropped, self.link.oversized, self.link.overflow),
            "exit_code": code,
            "max_rss_kb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss,
            "traffic": self.traffic.totals(),
        }
        if not self.tokens.going:  # ended before the rounds: whose tokens it waited for
            record.update(self.tokens.waiting())
        if error is not None:
            record["error"] = error
        self.log.write(record)
        self.log.close()
