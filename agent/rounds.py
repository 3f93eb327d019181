"""One robot's rounds and agreement as plain objects over what arrived: no zenoh, no clock.

agent/runtime.py is the transport shell around them: it puts what these objects make, waits
until the round's messages are in (agent/wire.py `Inbox`) or its deadline passes, and hands
over what was heard, by sender. Everything a round decides from that is here, so a team can
be stepped in memory (tests/agent/test_rounds.py) and must equal the batch form
(agent/simulate.py):

* `ModelRounds`: rounds 0..T-1: the message of round t, and h(t+1) from the states heard (a
  live neighbour not heard is ``absent``, one whose liveliness token is gone is ``gone``:
  agent/algorithms.py says what each algorithm does with them), with the round record's
  fields of its own (``estimate``, ``partial``, the flood's fields, ``final``);
* `Agreement`: rounds T..T+K-1 (agent/runtime.py module docstring, docs/protocol.md): the
  (robot, readout) pairs a robot knows, flooded until a settled round teaches it nothing;
* `Tokens`: the liveliness tokens seen (alive, ready, done, start) and what they mean;
* `RoundRecords`: the fields every round and agree record shares (who was heard, missing,
  late, dead, what was dropped), `heard_all` the condition that ends a round's wait;
* `Traffic`, `start_record`, `envelope_record`, `final_fields`: the rest of the log records.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable, Iterable, Mapping
from typing import Any

import numpy as np

from agent import keys, wire
from agent.bounds import level_bound
from agent.config import AgentConfig

#: ``finished(n, t)``: neighbour n is not waited for in round t (its final agreement message
#: came in an earlier round, or, for an algorithm that stops early, its ``done`` token is up)
Finished = Callable[[str, int], bool]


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


class Tokens:
    """The liveliness tokens I have seen (docs/protocol.md): my neighbours ``alive``,
    ``ready`` and ``done``, and the run's ``start``. A neighbour whose ``alive`` token goes
    once the rounds have begun (``going``) is marked dead in the inbox; one whose token comes
    back is revived there (it was cut off, not killed)."""

    def __init__(self, run: str, neighbors: frozenset[str], inbox: wire.Inbox) -> None:
        self.run, self.neighbors, self.inbox = run, neighbors, inbox
        self.alive: set[str] = set()
        self.ready: set[str] = set()
        self.done: set[str] = set()
        self.started = False
        self.going = False  # rounds have begun

    def seen(self, key: str, up: bool) -> dict[str, Any] | None:
        """A token put (``up``) or deleted on ``key``; the ``revived`` record it makes."""
        parsed = keys.parse(self.run, key)
        if parsed is None:
            return None
        what, robot = parsed
        if what == keys.START:
            self.started = self.started or up
            return None
        if robot not in self.neighbors or what not in ("alive", "ready", "done"):
            return None
        members = {"alive": self.alive, "ready": self.ready, "done": self.done}[what]
        record = None
        if up:
            if what == "alive" and robot in self.inbox.dead:
                # its token is back: it was cut off (a link down or lossy longer than the
                # lease, a stall), not killed; its states count again from now on
                self.inbox.revive(robot)
                record = {"type": "revived", "robot": robot, "round": self.inbox.round}
            members.add(robot)
        else:
            members.discard(robot)
            if what == "alive" and self.going:
                self.inbox.mark_dead(robot)
        return record

    def go(self) -> None:
        """The rounds begin: a neighbour gone between ready and go is dead."""
        self.going = True
        for n in self.neighbors - self.alive:
            self.inbox.mark_dead(n)

    def may_start(self, autostart: bool) -> bool:
        """The start token is up or, with ``--autostart``, every live neighbour is ready."""
        if self.started:
            return True
        return autostart and all(n in self.ready for n in self.neighbors & self.alive)

    def waiting(self) -> dict[str, list[str]]:
        """The final record's ``unseen`` and ``not_ready``, for a robot that ended before
        the rounds: whose tokens it was still waiting for."""
        return {
            "unseen": sorted(self.neighbors - self.alive),
            "not_ready": sorted(n for n in self.neighbors & self.alive if n not in self.ready),
        }


def heard_all(
    t: int,
    neighbors: Iterable[str],
    got: Mapping[str, Any],
    dropped: set[str],
    alive: set[str],
    finished: Finished,
) -> bool:
    """Round t's wait is over: every neighbour is heard, its state was dropped by an injected
    fault (it did arrive), it is no longer alive, or it is ``finished``."""
    return all(n in got or n in dropped or n not in alive or finished(n, t) for n in neighbors)


class RoundRecords:
    """The fields every ``round`` and ``agree`` record shares (docs/protocol.md, per-robot
    log), from the inbox's counters: each record counts the drops since the previous one
    (the first, those since the inbox was made: drops before round 0 count in round 0)."""

    def __init__(self, neighbors: frozenset[str], inbox: wire.Inbox) -> None:
        self.neighbors, self.inbox = neighbors, inbox
        self._counted: Counter[str] = Counter()  # drops already in a record
        self._injected_logged = 0  # injected drops already in a record

    def fields(
        self,
        kind: str,
        t: int,
        got: Mapping[str, Any],
        alive: set[str],
        finished: Finished,
        duration_ms: float,
    ) -> dict[str, Any]:
        """type, round, duration_ms, heard, missing, late, dead, dropped (and injected)."""
        silent = sorted(n for n in self.neighbors - set(got) if not finished(n, t))
        discarded = self.inbox.discarded(t)  # arrived, dropped by a fault: not late
        record: dict[str, Any] = {
            "type": kind,
            "round": t,
            "duration_ms": duration_ms,
            "heard": sorted(got),
            "missing": silent,
            "late": [n for n in silent if n in alive and n not in discarded],
            "dead": [n for n in silent if n not in alive],
            "dropped": dict(self.inbox.dropped - self._counted),
        }
        injected = self.inbox.injected
        if len(injected) > self._injected_logged:  # which fault dropped what
            record["injected"] = [list(x) for x in injected[self._injected_logged :]]
            self._injected_logged = len(injected)
        self._counted = Counter(self.inbox.dropped)
        return record


class ModelRounds:
    """Rounds 0..T-1 of one robot's algorithm (agent/algorithms.py): h, and what it sends."""

    def __init__(self, algo: Any, cfg: AgentConfig) -> None:
        self.algo, self.run, self.me = algo, cfg.run_id, cfg.id
        self.neighbors = frozenset(cfg.neighbors)
        self.steps: int = algo.steps
        self.h: np.ndarray = algo.start(cfg)

    def message(self, t: int, final: bool = False) -> wire.Message:
        """What I put in round t (``final``: the flood's last, once it is quiet)."""
        return self.algo.message(self.run, self.me, t, self.h, final=final)  # type: ignore[no-any-return]

    def step(
        self, t: int, got: Mapping[str, Any], alive: set[str], balls: Mapping[str, Any]
    ) -> None:
        """End of round t: h(t+1) from the messages heard (``got``, by sender) and, for a hop
        model, the balls that came with them (agent/hops.py)."""
        absent = [n for n in self.neighbors - set(got) if n in alive]
        gone = [n for n in self.neighbors if n not in alive]
        self.h = self.algo.step(self.h, got, absent, gone, t)
        if self.algo.ball is not None:
            self.algo.ball.hear(balls)

    def fields(self, t: int) -> dict[str, Any]:
        """Round t's record fields of its own, after `step`: ``estimate`` (and, for the
        learned model, ``partial``: true before the last model round), the algorithm's
        extras, and ``final`` once it is quiet (the flood)."""
        out: dict[str, Any] = {}
        estimate = self.algo.round_estimate(t, self.h)
        if estimate is not None:
            out["estimate"] = estimate
            if self.algo.partial_estimates:
                out["partial"] = t < self.steps - 1
        out.update(self.algo.round_extra())
        if self.algo.quiet():
            out["final"] = True
        return out

    def quiet(self) -> bool:
        """Nothing left to tell: stop before round T (only the flood)."""
        return bool(self.algo.quiet())


class Agreement:
    """The agreement on the team estimate (agent/runtime.py module docstring): the (robot,
    readout) pairs I know, and their robots' degrees, flooded until a settled round in which
    I learnt nothing; `agreed` is to_estimate(mean of the readouts known, in id order).

    A pair first learnt in my k-th agreement round is of a robot k hops away (``hops``):
    every robot puts every pair it knows each round, so in a round where every live
    neighbour was heard in time the pairs travel one hop a round. From those hop levels and
    the degrees gathered, `upper_bound` is a proven upper bound on lambda_2
    (agent/bounds.py), given only when every round of mine was settled (``clean``): a round
    that missed a neighbour anywhere reaches me as an unsettled message no later than the
    pairs it held back."""

    def __init__(
        self, me: str, value: float, degree: int, to_estimate: Callable[[float], float]
    ) -> None:
        self.me = me
        self.known: dict[str, float] = {me: float(value)}
        self.degrees: dict[str, int] = {me: int(degree)}
        self.settled = True  # what my next message says
        self.done = False  # my last round was quiet: the next message is my final one
        self._to_estimate = to_estimate
        self.hops: dict[str, int] = {me: 0}
        self.rounds = 0  # agreement rounds stepped
        self.clean = True  # every round settled (module docstring): my hop levels stand

    def message(self, run: str, t: int) -> wire.Agree:
        """What I put in round t: every pair I know (marked final once I am done)."""
        return wire.Agree(
            run, self.me, t, dict(self.known), settled=self.settled, final=self.done,
            degrees=dict(self.degrees),
        )  # fmt: skip

    def learn(self, values: Mapping[str, float], degrees: Mapping[str, int]) -> int:
        """Keep the pairs I did not know (what I knew stays); how many were new."""
        # set operations, not a Python loop over every pair: a message carries up to a
        # team's worth
        fresh = values.keys() - self.known.keys()
        if fresh:
            self.known.update({robot: values[robot] for robot in fresh})
            self.degrees.update({r: int(degrees.get(r, 0)) for r in fresh})
            self.hops.update(dict.fromkeys(fresh, self.rounds))
        return len(fresh)

    def upper_bound(self, team_size: int | None) -> float | None:
        """agent/bounds.py `level_bound` from my hop levels and the degrees gathered, or None:
        an unclean agreement (its levels may be wrong), a team I do not wholly know (fewer
        pairs than ``team_size``), or fewer than two robots."""
        if not self.clean or not team_size or len(self.known) != team_size or team_size < 2:
            return None
        ids = sorted(self.known)
        bound = level_bound(
            np.array([self.hops[r] for r in ids]), np.array([self.degrees[r] for r in ids])
        )
        return bound if np.isfinite(bound) else None

    def step(
        self,
        got: Mapping[str, wire.Agree],
        late: tuple[Mapping[str, float], Mapping[str, int]],
        any_late: bool,
    ) -> dict[str, Any]:
        """End of an agreement round: learn from the messages heard (in sender-id order: the
        first sender of a new pair wins) and the ``late`` ones (a neighbour catching up: they
        come last); ``any_late``: a live neighbour was not heard. Returns the agree record's
        known, agreed, settled and final."""
        before = len(self.known)
        self.rounds += 1
        for sender in sorted(got):
            self.learn(got[sender].values, got[sender].degrees)
        self.learn(*late)
        self.settled = not any_late and all(m.settled for m in got.values())
        # an unsettled round anywhere reaches me as an unsettled message, as fast as the
        # pairs it may have held back: my levels stand only if I never saw one
        self.clean = self.clean and self.settled and not late[0]
        self.done = self.settled and len(self.known) == before
        return {
            "known": len(self.known),
            "agreed": self.agreed(),
            "settled": self.settled,
            "final": self.done,
        }

    def agreed(self) -> float:
        """The team estimate agreed so far: to_estimate(mean of the readouts I know)."""
        # summed in robot-id order, so every robot that knows the same readouts gets the
        # same bits
        mean = float(np.mean([self.known[r] for r in sorted(self.known)]))
        return float(self._to_estimate(mean))


def dropped_total(inbox: Counter[str], oversized: int, overflow: int) -> dict[str, int]:
    """The final record's ``dropped``: the inbox's drops and those made on arrival
    (``oversized``, ``overflow``: agent/link.py), by reason, zeros left out."""
    total = Counter(inbox)
    total["oversized"] += oversized
    total["overflow"] += overflow
    return {k: v for k, v in total.items() if v}


def start_record(cfg: AgentConfig, algo: Any, agree_rounds: int) -> dict[str, Any]:
    """The log's first record (docs/protocol.md)."""
    rand = algo.random_input
    return {
        "type": "start",
        "robot": cfg.id,
        "run": cfg.run_id,
        "neighbors": sorted(cfg.neighbors),
        "estimator": algo.name,
        "weights": cfg.weights or None,
        "readout": algo.readout,
        "steps": algo.steps,
        "hidden_size": algo.hidden_size,
        "seed": cfg.seed,
        "team_size": cfg.team_size,
        "random_input": None if rand is None else rand.tolist(),
        "agree_rounds": agree_rounds,
    }


def envelope_record(envelope: Mapping[str, Any] | None, degree: int) -> dict[str, Any] | None:
    """The ``envelope`` warning when my degree is outside what the model was trained on."""
    if envelope is None or envelope["degree"][0] <= degree <= envelope["degree"][1]:
        return None
    lo, hi = envelope["degree"]
    return {
        "type": "envelope",
        "warning": f"my degree {degree} is outside the model's training range "
        f"{lo}..{hi}: my estimate may be far off",
        "degree": degree,
        "trained_degree": envelope["degree"],
    }


def final_fields(
    algo: Any,
    h: np.ndarray,
    status: str,
    agreement: Agreement | None,
    going: bool,
    team_size: int | None = None,
) -> dict[str, Any]:
    """The final record's fields that come from the algorithm and the agreement: estimate,
    readout, agreed, agreed_over, state, hops, the algorithm's extras (once the rounds
    began) and, when done, the intervals (agent/interval.py) and the agreement's
    `Agreement.upper_bound` (``team_size``: the robot's --team-size)."""
    done = status == "done"
    local = done and algo.readout == "local"
    agreed = agreement.agreed() if done and agreement is not None else None
    degrees = {} if agreement is None else agreement.degrees
    out: dict[str, Any] = {
        "estimate": algo.estimate_local(h) if local else None,
        "readout": algo.readout,
        "agreed": agreed,
        "agreed_over": 0 if agreement is None else len(agreement.known),
        "state": [float(x) for x in h],
    }
    if algo.ball is not None:  # ball sizes |B(1)|..|B(t)| (agent/hops.py)
        out["hops"] = list(algo.ball.sizes)
    if going:
        out.update(algo.final_extra())
    if done:  # error bars: none without a calibration
        interval = algo.interval_local(h, degrees) if local else None
        band = None if agreed is None else algo.interval_agreed(agreed, degrees)
        out["interval"] = None if interval is None else list(interval)
        out["agreed_interval"] = None if band is None else list(band)
        out["upper_bound"] = None if agreement is None else agreement.upper_bound(team_size)
    return out
