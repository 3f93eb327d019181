"""The agent's options: command-line flags over an optional JSON robot config file.

Every option is a field of `AgentConfig` with a default and a one-line help. A robot config
file (``--robot-config FILE``) is a JSON object whose keys are field names (the flag names
with ``_``); unknown keys are errors; flags given on the command line override it.
"""

from __future__ import annotations

import argparse
import functools
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any, cast

from agent import keys
from agent.cliparse import StrictParser
from agent.faults import DelayRule, DropRule, FaultError, parse_delay, parse_drop

MODES = ("peer", "client")
#: zenoh reliability of the state publisher; over tcp and tls links both ride the one TCP
#: stream, which retransmits what a lossy link loses (benchmarks/netns_loss.py: docs/netns.md)
RELIABILITIES = ("reliable", "best_effort")
ESTIMATORS = ("gnn", "classical", "flood")
#: the classical estimator's default and least rounds (agent/classical.py)
CLASSICAL_ROUNDS, CLASSICAL_MIN_ROUNDS = 200, 3
#: the flood estimator's most rounds by default (agent/flood.py: it stops by itself at its
#: eccentricity + 3 in a fault-free team, so this is a cap: a team's hop diameter + 3)
FLOOD_ROUNDS, FLOOD_MIN_ROUNDS = 128, 1
#: estimators that take --rounds (and no weights file), with their least rounds
ROUND_ESTIMATORS = {"classical": CLASSICAL_MIN_ROUNDS, "flood": FLOOD_MIN_ROUNDS}
MAX_ROUNDS = 1_000_000
#: defaults the orchestrator shares (orchestrator/options.py): declared once, here
ROUND_TIMEOUT_MS = 2000.0
LEASE_MS = 1000
#: default cap on agreement rounds: exact flooding needs (team eccentricity + 1) rounds, which
#: is under 100 for every connected team of up to 100 robots (the diameter is at most n - 1)
AGREE_ROUNDS = 100
MAX_AGREE_ROUNDS = 10_000
MAX_PROGRESS_EVERY = 1_000_000


class ConfigError(ValueError):
    """A bad flag or robot config file; the message is one line."""


def _delay(text: str) -> DelayRule:
    try:
        return parse_delay(text)
    except FaultError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _drop(text: str) -> DropRule:
    try:
        return parse_drop(text)
    except FaultError as exc:  # argparse shows an ArgumentTypeError's own message
        raise argparse.ArgumentTypeError(str(exc)) from None


def _id_list(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def _text(value: Any) -> str:
    """One value as a flag takes it: floats exact (repr), rules in their own text form."""
    if isinstance(value, DelayRule | DropRule):
        return value.to_text()
    return repr(value) if isinstance(value, float) else str(value)


@dataclass(frozen=True)
class Kind:
    """How one option is written on the command line and in a robot config file."""

    name: str
    parse: Any = str  # argparse ``type`` (text -> value)
    file_types: tuple[type, ...] = (str,)  # JSON types a robot config file may give
    repeat: bool = False  # flag repeatable; the field is a tuple of values
    boolean: bool = False  # a switch, no value
    text: Any = _text  # how `to_argv` writes a value (each item, for a repeatable flag)


STR = Kind("str")
INT = Kind("int", int, (int,))
FLOAT = Kind("float", float, (int, float))
#: a duration (the field's name ends in _ms or _s): at most a day, >= 0 (`check_durations`)
DURATION = Kind("duration", float, (int, float))
#: a deadline: a duration > 0
TIMEOUT = Kind("timeout", float, (int, float))
SWITCH = Kind("switch", file_types=(bool,), boolean=True)
IDS = Kind("ids", _id_list, (list, str), text=",".join)
ENDPOINTS = Kind("endpoints", str, (list,), repeat=True)
DELAY = Kind("delay", _delay, (int, float, str))
DROPS = Kind("drops", _drop, (list,), repeat=True)
PATH = Kind("path", Path)


def _vector(text: str) -> tuple[float, ...]:
    """``0.05,0`` -> (0.05, 0.0); argparse shows the error of anything else."""
    try:
        return tuple(float(x) for x in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not comma-separated numbers (such as 0.05,0)"
        ) from None


#: comma-separated numbers (a position, a velocity, a box)
VECTOR = Kind("vector", _vector, (list,), text=lambda v: ",".join(repr(x) for x in v))
#: what a robot that acts may run (agent/acting.py): an estimator with a Fiedler vector
CONTROLLERS = ("goal", "connectivity", "learned")
ACTING_ESTIMATORS = ("flood", "classical")


def opt(
    default: Any,
    help: str,
    kind: Kind = STR,
    *,
    group: str = "",
    metavar: str | None = None,
    short: str | None = None,
    choices: tuple[str, ...] | None = None,
    shown: str | None = None,
    cli: bool = True,
) -> Any:
    """One option, declared once: its default, help, kind, and where --help shows it. An
    option whose default is None may be None (unset) in a robot config file. ``shown``
    replaces the default --help names; ``cli=False``: a Python-API option, no flag."""
    meta = {"help": help, "kind": kind, "group": group, "metavar": metavar, "short": short}
    meta["choices"], meta["shown"], meta["cli"] = choices, shown, cli
    meta["optional"] = default is None
    return field(default=default, metadata=meta)


#: the most any duration option may be: a day (86,400 s); a longer deadline is a typo, and
#: the run's certificates must outlive its deadlines (orchestrator/plan.py)
MAX_DURATION_S = 86_400.0


def flag(name: str) -> str:
    """The flag of field ``name``: ``round_timeout_ms`` -> ``--round-timeout-ms``."""
    return "--" + name.replace("_", "-")


def check_duration(name: str, value: Any, *, positive: bool = False) -> None:
    """A duration option (``name`` ends in _ms or _s): a finite number in 0..a day (> 0
    when ``positive``); ConfigError naming the flag and the bound."""
    most = MAX_DURATION_S * (1000.0 if name.endswith("_ms") else 1.0)
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{flag(name)} must be a number, not {value!r}")
    low = "> 0" if positive else ">= 0"
    if not math.isfinite(value) or value < 0 or (positive and value == 0) or value > most:
        raise ConfigError(
            f"{flag(name)} must be {low} and at most {most:.0f} (a day), not {value:g}"
        )


def check_durations(options: Any) -> None:
    """Every DURATION and TIMEOUT field of dataclass ``options`` that is set (not None):
    `check_duration`. The agent's and the orchestrator's options are checked here."""
    for f in fields(options):
        kind, value = f.metadata.get("kind"), getattr(options, f.name)
        if kind in (DURATION, TIMEOUT) and value is not None:
            check_duration(f.name, value, positive=kind is TIMEOUT)


def check_int(name: str, value: Any, lo: int, hi: int, why: str = "") -> None:
    """An integer option in lo..hi; ConfigError naming the flag (and ``why``, if given)."""
    if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
        raise ConfigError(f"{flag(name)} must be an integer in {lo}..{hi}{why}, not {value!r}")


def check_estimator(estimator: str, weights: bool, rounds: Any, moving: bool = False) -> None:
    """The estimator, its weights file (gnn only) and its --rounds (classical, flood, and a
    GNN on a moving team: its rounds in all, in windows of T, agent/moving.py)."""
    if estimator not in ESTIMATORS:
        raise ConfigError(f"--estimator must be one of {ESTIMATORS}, not {estimator!r}")
    if estimator == "gnn":
        if rounds is not None and not moving:
            raise ConfigError(
                "--rounds is for --estimator classical or flood, or a moving team (a GNN's T "
                "is in its weights file)"
            )
        if rounds is not None:
            check_int("rounds", rounds, 1, MAX_ROUNDS)
        return
    if weights:
        raise ConfigError(f"--weights is for --estimator gnn ({estimator} needs none)")
    if rounds is not None:
        check_int("rounds", rounds, ROUND_ESTIMATORS[estimator], MAX_ROUNDS)


#: the least zenoh lease taken: on 2 cores (`orchestrator run T --lease-ms L`, 2026-12-17)
#: ring10 got ready at 4 ms and never at 1-2 ms; rgg50 never at 10 or 50 ms (links expire
#: while 50 robots start), and ran at 100 ms (docs/orchestrator.md)
MIN_LEASE_MS, MAX_LEASE_MS = 100, 3_600_000
LEASE_WHY = " (a shorter lease expires links while robots start)"


@dataclass(frozen=True)
class AgentConfig:
    """Everything one robot needs; `parse_args` fills it from flags and a robot config file.
    Each field is one option: argparse (`build_parser`), the robot config file (`_from_file`)
    and the command-line writer (`to_argv`) are all built from these declarations."""

    id: str = opt("", "this robot's id (required)")
    neighbors: tuple[str, ...] = opt(
        (), "neighbour ids, comma separated ('' for none; required)", IDS, metavar="A,B,..."
    )
    weights: str = opt("", "exported weights file (required with --estimator gnn)", metavar="FILE")
    estimator: str = opt(
        "gnn",
        "the robot's algorithm: gnn (the exported weights), classical (distributed power "
        "iteration, agent/classical.py) or flood (link-state flooding and an exact local "
        "solve, agent/flood.py); the last two need no weights file",
        choices=ESTIMATORS,
    )
    rounds: int | None = opt(
        None,
        f"--estimator classical: communication rounds in all (default {CLASSICAL_ROUNDS}; at "
        f"least {CLASSICAL_MIN_ROUNDS}); --estimator flood: the most rounds (default "
        f"{FLOOD_ROUNDS}; it stops by itself once exact); a GNN's T is in its weights file "
        "(with --links: N rounds, a multiple of T, in windows of T, agent/moving.py)",
        INT, metavar="N",
    )  # fmt: skip
    run_id: str = opt("", "run id; namespaces every key (required)")
    log: str = opt("-", "JSON-lines log file; '-' is stdout", metavar="FILE")
    mode: str = opt("peer", "zenoh mode: peer or client", group="zenoh", choices=MODES)
    listen: tuple[str, ...] = opt(
        (), "zenoh endpoint to listen on (repeatable)", ENDPOINTS,
        group="zenoh", metavar="ENDPOINT", short="-l",
    )  # fmt: skip
    connect: tuple[str, ...] = opt(
        (), "zenoh endpoint to dial: neighbours, router (repeatable)", ENDPOINTS,
        group="zenoh", metavar="ENDPOINT", short="-e",
    )  # fmt: skip
    config: str | None = opt(
        None, "zenoh JSON5 config file; the flags above override it",
        group="zenoh", metavar="FILE", short="-c",
    )  # fmt: skip
    multicast_scouting: bool = opt(
        False, "zenoh multicast scouting (off: robots dial explicitly)", SWITCH, group="zenoh"
    )
    lease_ms: int = opt(LEASE_MS, "zenoh link lease (keep_alive 4)", INT, group="zenoh")
    reliability: str = opt(
        "reliable", "zenoh reliability of my states (docs/netns.md measured both)",
        group="zenoh", choices=RELIABILITIES,
    )  # fmt: skip
    tls_ca: str | None = opt(
        None, "the run's CA certificate (PEM): every link mutual TLS, with the per-robot ACL "
        "of agent/security.py; needs --tls-cert and --tls-key and tls/ endpoints",
        group="security", metavar="FILE",
    )  # fmt: skip
    tls_cert: str | None = opt(
        None, "my certificate (PEM, CN robot-<id>, from the run's CA)",
        group="security", metavar="FILE",
    )  # fmt: skip
    tls_key: str | None = opt(None, "my private key (PEM)", group="security", metavar="FILE")
    round_timeout_ms: float = opt(
        ROUND_TIMEOUT_MS, "round deadline: skip neighbours not heard by then", TIMEOUT,
        group="rounds",
    )  # fmt: skip
    period_ms: float = opt(
        0.0, "fixed round period; 0 = as fast as messages allow", DURATION, group="rounds"
    )
    lockstep: bool = opt(
        False, "with --period-ms P: a round begins when the last one ends, not on the clock; "
        "P is the world's time step only (a moving team's, a robot's dt)", SWITCH,
        group="rounds",
    )  # fmt: skip
    ready_timeout_s: float = opt(
        30.0, "exit 3 if not ready this long after joining, or not started after ready",
        TIMEOUT, group="rounds",
    )  # fmt: skip
    autostart: bool = opt(
        False, "start when all neighbours are ready (no orchestrator)", SWITCH, group="rounds"
    )
    team_size: int | None = opt(
        None,
        "robots in the team (the roster): the input of a model with the log_size feature "
        "(the orchestrator passes it; needed by such a model)",
        INT, group="rounds", metavar="N",
    )  # fmt: skip
    agree_rounds: int = opt(
        AGREE_ROUNDS,
        "most agreement rounds after the T model rounds (0: none); a robot stops sooner, "
        "once a round with every live neighbour heard teaches it nothing new",
        INT, group="rounds", metavar="K",
    )  # fmt: skip
    progress_every: int = opt(
        1,
        "put my round on the progress key (for the orchestrator's display) every K rounds "
        "(0: never); a big team's orchestrator asks for less",
        INT, group="rounds", metavar="K",
    )  # fmt: skip
    parent_pid: int | None = opt(
        None,
        "check every 0.25 s that PID is still my parent; once it is not (the orchestrator "
        "that spawned me died), SIGTERM myself: the run ends with status terminated",
        INT, group="rounds", metavar="PID",
    )  # fmt: skip
    links: str | None = opt(
        None,
        "a moving team: the team's links of every round (agent/schedule.py; the "
        "orchestrator writes it); my --neighbors are then every robot I am ever linked to, "
        "and round r waits for and hears only round r's",
        group="rounds", metavar="FILE",
    )  # fmt: skip
    controller: str | None = opt(
        None,
        "a robot that acts (agent/acting.py): it moves itself from --start, each round at "
        "the velocity this controller gives: goal (straight to --goal) or connectivity "
        "(to --goal while keeping the team's lambda_2 up, agent/control.py) or learned (a "
        "GNN policy that imitates connectivity, --policy FILE, agent/policy.py); needs "
        "--start, --goal, --range, --speed-max, --period-ms and --rounds; my --neighbors "
        "are then the whole team, and round r links me to those within --range of me",
        group="acting", choices=CONTROLLERS,
    )  # fmt: skip
    policy: str | None = opt(
        None, "--controller learned: the policy file (docs/policy.md)", group="acting",
        metavar="FILE",
    )  # fmt: skip
    start: tuple[float, ...] | None = opt(
        None, "a robot that acts: where I start (X,Y)", VECTOR, group="acting", metavar="X,Y"
    )
    goal: tuple[float, ...] | None = opt(
        None, "a robot that acts: where I go (X,Y)", VECTOR, group="acting", metavar="X,Y"
    )
    range: float | None = opt(
        None, "a robot that acts: the radio range (links shorter than it)", FLOAT,
        group="acting", metavar="R",
    )  # fmt: skip
    speed_max: float | None = opt(
        None, "a robot that acts: my speed limit, position units per second", FLOAT,
        group="acting", metavar="V",
    )  # fmt: skip
    exit_at_round: int | None = opt(
        None, "fault: log, then SIGKILL itself at the start of round R", INT,
        group="fault hooks", metavar="R",
    )  # fmt: skip
    stop_at_round: int | None = opt(
        None, "fault: log, then SIGSTOP itself at the start of round R", INT,
        group="fault hooks", metavar="R",
    )  # fmt: skip
    delay_ms: DelayRule | None = opt(
        None, "fault: hold outgoing states D ms in rounds FROM..UNTIL-1", DELAY,
        group="fault hooks", metavar="D[:FROM[:UNTIL]]",
    )  # fmt: skip
    delay_jitter_ms: float = opt(
        0.0, "fault: add a uniform -J..+J ms to each delay", FLOAT,
        group="fault hooks", metavar="J",
    )  # fmt: skip
    drop: tuple[DropRule, ...] = opt(
        (), "fault: drop states from SENDER with probability P in rounds FROM..UNTIL-1 "
        "(repeatable)", DROPS, group="fault hooks", metavar="SENDER:P[:FROM[:UNTIL]]",
    )  # fmt: skip
    seed: int = opt(
        0,
        "run seed, the same for every robot: drop coins, delay jitter and the random input "
        "derive from it and the robot ids (agent/inputs.py)",
        INT, group="rounds",
    )  # fmt: skip

    def validate(self) -> AgentConfig:
        """Check ids, ranges and cross-field rules; raise ConfigError naming the problem."""
        try:
            keys.check_id(self.id)
            keys.check_id(self.run_id, "run id")
            for n in self.neighbors:
                keys.check_id(n, "neighbour id")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        moving = self.links is not None or self.acts
        check_estimator(self.estimator, bool(self.weights), self.rounds, moving)
        if self.estimator == "gnn" and not self.weights:
            raise ConfigError("--weights is required")
        if self.id in self.neighbors:
            raise ConfigError(f"robot {self.id!r} lists itself as a neighbour")
        if len(set(self.neighbors)) != len(self.neighbors):
            raise ConfigError(f"duplicate neighbour ids in {list(self.neighbors)}")
        if self.mode not in MODES:
            raise ConfigError(f"--mode must be one of {MODES}, not {self.mode!r}")
        check_durations(self)
        if self.lockstep and not self.period_ms > 0:
            raise ConfigError("--lockstep needs --period-ms P > 0 (the world's time step)")
        if not math.isfinite(self.delay_jitter_ms) or self.delay_jitter_ms < 0:
            raise ConfigError(f"--delay-jitter-ms must be >= 0, not {self.delay_jitter_ms}")
        check_int("lease_ms", self.lease_ms, MIN_LEASE_MS, MAX_LEASE_MS, LEASE_WHY)
        check_int("progress_every", self.progress_every, 0, MAX_PROGRESS_EVERY)
        check_int("agree_rounds", self.agree_rounds, 0, MAX_AGREE_ROUNDS)
        self._check_security()
        if self.team_size is not None and not 1 <= self.team_size <= 1_000_000:
            raise ConfigError(f"--team-size must be in 1..1000000, not {self.team_size}")
        for name in ("exit_at_round", "stop_at_round"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, not {value}")
        for rule in self.drop:
            if rule.sender not in self.neighbors:
                raise ConfigError(f"--drop names {rule.sender!r}, which is not a neighbour")
        check_acting(self)
        return self

    @property
    def acts(self) -> bool:
        """A robot that acts (``--controller``, agent/acting.py)."""
        return self.controller is not None

    @property
    def secure(self) -> bool:
        return self.tls_ca is not None

    def _check_security(self) -> None:
        given = [n for n in ("tls_ca", "tls_cert", "tls_key") if getattr(self, n) is not None]
        if given and len(given) < 3:
            missing = sorted({"tls_ca", "tls_cert", "tls_key"} - set(given))
            flags = ", ".join("--" + n.replace("_", "-") for n in missing)
            raise ConfigError(f"TLS needs all of --tls-ca, --tls-cert, --tls-key: give {flags}")
        endpoints = [*self.listen, *self.connect]
        if given:
            plain = [e for e in endpoints if not e.startswith("tls/")]
            if plain:
                raise ConfigError(f"with --tls-ca every endpoint must be tls/..., not {plain[0]!r}")
        elif any(e.startswith("tls/") for e in endpoints):
            raise ConfigError("tls/ endpoints need --tls-ca, --tls-cert and --tls-key")

    def check_files(self) -> None:
        """The credential files and the links file exist (checked when the robot starts, not
        when an orchestrator plans it: it makes them when the run starts)."""
        for name in ("tls_ca", "tls_cert", "tls_key", "links", "policy"):
            path = getattr(self, name)
            if path is not None and not os.path.isfile(path):
                raise ConfigError(f"--{name.replace('_', '-')} {path}: no such file")

    def to_argv(self) -> list[str]:
        """The command line that `parse_args` turns back into this config: the one writer
        of an agent's flags (the orchestrator builds every robot's argv with it). Options
        at their default are left out; floats are written with ``repr`` (exact)."""
        default = AgentConfig()
        argv: list[str] = []
        for f in fields(self):
            value, kind = getattr(self, f.name), f.metadata["kind"]
            if value == getattr(default, f.name) and f.name not in _ALWAYS:
                continue
            if f.name == "weights" and not value:  # the classical estimator has none
                continue
            flag = "--" + f.name.replace("_", "-")
            if kind.boolean:
                argv.append(flag if value else "--no-" + flag[2:])
            elif kind.repeat:
                for item in value:
                    argv += [flag, kind.text(item)]
            else:
                text = kind.text(value)  # "--start=-1.5,2": a value argparse reads as a value
                argv += [f"{flag}={text}"] if text.startswith("-") else [flag, text]
        return argv

    def check_model(self, config: Any, steps: int | None = None) -> None:
        """What this robot's options must give the model (a weights.ModelConfig): the fault
        rounds inside its rounds (``steps``; default its ``--rounds``, a moving team's
        windows, or the model's T), and the team size if it takes one."""
        self.check_steps(steps or (config.steps if self.rounds is None else self.rounds))
        if "log_size" in config.features:
            if self.team_size is None:
                raise ConfigError("this model takes the team size: give --team-size N")
            if self.team_size < len(self.neighbors) + 1:
                raise ConfigError(
                    f"--team-size {self.team_size} is smaller than me and my "
                    f"{len(self.neighbors)} neighbours"
                )

    def check_steps(self, steps: int) -> None:
        """Fault rounds must fall inside the T model rounds and the agreement rounds."""
        last = steps + self.agree_rounds
        for name in ("exit_at_round", "stop_at_round"):
            value = getattr(self, name)
            if value is not None and value >= last:
                raise ConfigError(
                    f"--{name.replace('_', '-')} {value} is past the last round ({last - 1})"
                )


#: written by `to_argv` even at their default (a robot's identity and model)
_ALWAYS = ("id", "neighbors", "weights", "run_id")


def check_acting(cfg: AgentConfig) -> None:
    """A robot that acts has a start, a goal, a range, a speed limit, a period and
    rounds, runs an estimator with a Fiedler vector, and reads no links file."""
    given = [
        n for n in ("start", "goal", "range", "speed_max", "policy") if getattr(cfg, n) is not None
    ]
    if not cfg.acts:
        if given:
            raise ConfigError(
                f"--{given[0].replace('_', '-')} is for a robot that acts: give --controller"
            )
        return
    if cfg.controller not in CONTROLLERS:
        raise ConfigError(f"--controller must be one of {CONTROLLERS}, not {cfg.controller!r}")
    for name in ("start", "goal", "range", "speed_max"):
        if getattr(cfg, name) is None:
            raise ConfigError(f"--controller needs --{name.replace('_', '-')}")
    assert cfg.start is not None and cfg.goal is not None
    for name, p in (("start", cfg.start), ("goal", cfg.goal)):
        if len(p) not in (2, 3) or not all(map(math.isfinite, p)):
            raise ConfigError(f"--{name} must be 2 or 3 finite numbers, not {p}")
    if len(cfg.start) != len(cfg.goal):
        raise ConfigError("--start and --goal must have as many coordinates")
    for name in ("range", "speed_max"):
        value = getattr(cfg, name)
        if not (math.isfinite(value) and value > 0):
            raise ConfigError(f"--{name.replace('_', '-')} must be a finite number > 0")
    if cfg.estimator not in ACTING_ESTIMATORS:
        raise ConfigError(
            f"a robot that acts runs --estimator {' or '.join(ACTING_ESTIMATORS)} (the "
            f"controller needs a Fiedler vector), not {cfg.estimator}"
        )
    if (cfg.controller == "learned") != (cfg.policy is not None):
        raise ConfigError("--policy FILE is for --controller learned, and it needs one")
    if cfg.links is not None:
        raise ConfigError("--controller and --links are two kinds of moving team: give one")
    if not cfg.period_ms > 0 or cfg.rounds is None:
        raise ConfigError("--controller needs --period-ms P > 0 and --rounds N (its clock)")


class _Parser(StrictParser):
    def error(self, message: str) -> Any:  # one line, no usage dump
        raise ConfigError(message + self.hint(message))


def add_options(parser: argparse.ArgumentParser, cls: type) -> None:
    """One flag per `opt` field of dataclass ``cls`` (those with ``cli``), with its help,
    default, kind and choices; every flag defaults to 'not given' (argparse.SUPPRESS), so
    `values_from` returns only what was given. The agent's and the orchestrator's run
    options are both built here."""
    groups: dict[str, Any] = {"": parser}
    defaults = cls()
    for f in fields(cls):
        meta, kind = f.metadata, f.metadata["kind"]
        if not meta["cli"]:
            continue
        group = meta["group"]
        if group not in groups:
            groups[group] = parser.add_argument_group(group)
        d = getattr(defaults, f.name)
        shown = "off" if d is False else ("" if d in ("", (), None) or d is True else d)
        shown = meta["shown"] if meta["shown"] is not None else shown
        text = meta["help"] + (f" (default: {shown})" if shown != "" else "")
        names = [meta["short"]] if meta["short"] else []
        names.append(flag(f.name))
        kw: dict[str, Any] = {"help": text, "default": argparse.SUPPRESS}
        if kind.boolean:
            kw["action"] = argparse.BooleanOptionalAction
        else:
            kw["type"] = kind.parse
            if meta["metavar"]:
                kw["metavar"] = meta["metavar"]
            if meta["choices"]:
                kw["choices"] = meta["choices"]
            if kind.repeat:
                kw["action"] = "append"
        groups[group].add_argument(*names, **kw)


def values_from(ns: argparse.Namespace | dict[str, Any], cls: type) -> dict[str, Any]:
    """The fields of ``cls`` given in a namespace parsed by `add_options` (repeatable flags
    as tuples); pass them to ``dataclasses.replace(cls(), **values)``."""
    given = vars(ns) if isinstance(ns, argparse.Namespace) else ns
    out: dict[str, Any] = {}
    for f in fields(cls):
        if f.name in given:
            value = given[f.name]
            out[f.name] = tuple(value) if f.metadata["kind"].repeat else value
    return out


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser, built from the fields of `AgentConfig`; every flag defaults to
    'not given' so the robot config file can fill it."""
    p = _Parser(
        prog="gnn-agent",
        description="One robot: exchange states with its neighbours over Zenoh for T rounds "
        "and estimate lambda_2 with the exported gated GNN (see docs/protocol.md).",
        argument_default=argparse.SUPPRESS,
    )
    p.add_argument("--robot-config", metavar="FILE", help="JSON file holding any of these keys")
    add_options(p, AgentConfig)
    return p


def _from_file(path: str) -> dict[str, Any]:
    try:
        with open(path, encoding="utf-8") as fh:
            data = json.load(fh)
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read robot config ({exc.strerror or exc})") from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: robot config must be a JSON object")
    declared = {f.name: f for f in fields(AgentConfig)}
    unknown = sorted(set(data) - set(declared))
    if unknown:
        raise ConfigError(f"{path}: unknown keys {unknown}; known: {sorted(declared)}")
    out: dict[str, Any] = {}
    for name, value in data.items():
        meta = declared[name].metadata
        kind: Kind = meta["kind"]
        if value is None and meta["optional"]:
            out[name] = None
            continue
        if isinstance(value, bool) != (kind.file_types == (bool,)) or not isinstance(
            value, kind.file_types
        ):
            raise ConfigError(f"{path}: {name!r} has the wrong type ({type(value).__name__})")
        value = cast(Any, value)  # a JSON value of one of the kind's types
        try:
            if kind.repeat:
                if not all(isinstance(x, str) for x in value):
                    raise ConfigError(f"{path}: {name!r} must be a list of strings")
                out[name] = tuple(kind.parse(x) for x in value)
            elif kind is IDS:
                items = _id_list(value) if isinstance(value, str) else value
                if not all(isinstance(x, str) for x in items):
                    raise ConfigError(f"{path}: {name!r} must be a list of strings")
                out[name] = tuple(items)
            elif kind is DELAY:
                out[name] = parse_delay(str(value))
            else:
                out[name] = value
        except (FaultError, argparse.ArgumentTypeError) as exc:
            raise ConfigError(f"{path}: {name} {exc}") from None
    return out


@functools.cache
def _parser() -> argparse.ArgumentParser:
    """The parser, built once per process (and so once in the zygote for all its robots:
    parse_args does not change it)."""
    return build_parser()


def parse_args(argv: Sequence[str] | None = None) -> AgentConfig:
    """Flags over the robot config file over the defaults; raises ConfigError (one line)."""
    ns = vars(_parser().parse_args(argv))
    values: dict[str, Any] = {}
    file_path = ns.pop("robot_config", None)
    if file_path is not None:
        values.update(_from_file(file_path))
    values.update(values_from(ns, AgentConfig))
    required = ["id", "weights", "run_id"]
    if values.get("estimator") in ROUND_ESTIMATORS:
        required.remove("weights")
    missing = [n for n in required if not values.get(n)]
    if "neighbors" not in values:
        missing.insert(1, "neighbors")
    if missing:
        flags = ", ".join("--" + n.replace("_", "-") for n in missing)
        raise ConfigError(f"missing required option(s): {flags}")
    return replace(AgentConfig(), **values).validate()
