"""The agent's options: command-line flags over an optional JSON robot config file.

Every option is a field of `AgentConfig` with a default and a one-line help. A robot config
file (``--robot-config FILE``) is a JSON object whose keys are field names (the flag names
with ``_``); unknown keys are errors; flags given on the command line override it.
"""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from typing import Any

from agent import keys
from agent.faults import DelayRule, DropRule, FaultError, parse_delay, parse_drop

MODES = ("peer", "client")
#: default cap on agreement rounds: exact flooding needs (team eccentricity + 1) rounds, which
#: is under 100 for every connected team of up to 100 robots (the diameter is at most n - 1)
AGREE_ROUNDS = 100
MAX_AGREE_ROUNDS = 10_000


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


@dataclass(frozen=True)
class AgentConfig:
    """Everything one robot needs; `parse_args` fills it from flags and a robot config file."""

    id: str = field(default="", metadata={"help": "this robot's id (required)"})
    neighbors: tuple[str, ...] = field(
        default=(), metadata={"help": "neighbour ids, comma separated ('' for none; required)"}
    )
    weights: str = field(default="", metadata={"help": "exported weights file (required)"})
    run_id: str = field(default="", metadata={"help": "run id; namespaces every key (required)"})
    log: str = field(default="-", metadata={"help": "JSON-lines log file; '-' is stdout"})
    mode: str = field(default="peer", metadata={"help": "zenoh mode: peer or client"})
    listen: tuple[str, ...] = field(
        default=(), metadata={"help": "zenoh endpoint to listen on (repeatable)"}
    )
    connect: tuple[str, ...] = field(
        default=(), metadata={"help": "zenoh endpoint to dial: neighbours, router (repeatable)"}
    )
    config: str | None = field(
        default=None, metadata={"help": "zenoh JSON5 config file; the flags above override it"}
    )
    multicast_scouting: bool = field(
        default=False, metadata={"help": "zenoh multicast scouting (off: robots dial explicitly)"}
    )
    lease_ms: int = field(default=1000, metadata={"help": "zenoh link lease (keep_alive 4)"})
    round_timeout_ms: float = field(
        default=2000.0, metadata={"help": "round deadline: skip neighbours not heard by then"}
    )
    period_ms: float = field(
        default=0.0, metadata={"help": "fixed round period; 0 = as fast as messages allow"}
    )
    ready_timeout_s: float = field(
        default=30.0,
        metadata={
            "help": "exit 3 if not ready this long after joining, or not started after ready"
        },
    )
    autostart: bool = field(
        default=False, metadata={"help": "start when all neighbours are ready (no orchestrator)"}
    )
    parent_pid: int | None = field(
        default=None,
        metadata={
            "help": "exit (status terminated) within 0.5 s once this process is no longer my "
            "parent: the orchestrator that spawned me died"
        },
    )
    agree_rounds: int = field(
        default=AGREE_ROUNDS,
        metadata={
            "help": "most agreement rounds after the T model rounds (0: none); a robot stops "
            "sooner, once a round with every live neighbour heard teaches it nothing new"
        },
    )
    exit_at_round: int | None = field(
        default=None, metadata={"help": "fault: log, then SIGKILL itself at the start of round R"}
    )
    stop_at_round: int | None = field(
        default=None, metadata={"help": "fault: log, then SIGSTOP itself at the start of round R"}
    )
    delay_ms: DelayRule | None = field(
        default=None, metadata={"help": "fault: hold outgoing states D ms in rounds R0..R1"}
    )
    delay_jitter_ms: float = field(
        default=0.0, metadata={"help": "fault: add a uniform -J..+J ms to each delay"}
    )
    drop: tuple[DropRule, ...] = field(
        default=(),
        metadata={"help": "fault: drop states from FROM with probability P in rounds R0..R1"},
    )
    seed: int = field(
        default=0,
        metadata={
            "help": "run seed, the same for every robot: drop coins, delay jitter and the "
            "random input derive from it and the robot ids (agent/inputs.py)"
        },
    )

    def validate(self) -> AgentConfig:
        """Check ids, ranges and cross-field rules; raise ConfigError naming the problem."""
        try:
            keys.check_id(self.id)
            keys.check_id(self.run_id, "run id")
            for n in self.neighbors:
                keys.check_id(n, "neighbour id")
        except ValueError as exc:
            raise ConfigError(str(exc)) from None
        if not self.weights:
            raise ConfigError("--weights is required")
        if self.id in self.neighbors:
            raise ConfigError(f"robot {self.id!r} lists itself as a neighbour")
        if len(set(self.neighbors)) != len(self.neighbors):
            raise ConfigError(f"duplicate neighbour ids in {list(self.neighbors)}")
        if self.mode not in MODES:
            raise ConfigError(f"--mode must be one of {MODES}, not {self.mode!r}")
        for name in ("round_timeout_ms", "period_ms", "ready_timeout_s", "delay_jitter_ms"):
            value = getattr(self, name)
            if not math.isfinite(value) or value < 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, not {value}")
        if self.round_timeout_ms <= 0 or self.ready_timeout_s <= 0 or self.lease_ms <= 0:
            raise ConfigError("--round-timeout-ms, --ready-timeout-s, --lease-ms must be > 0")
        if not 0 <= self.agree_rounds <= MAX_AGREE_ROUNDS:
            raise ConfigError(
                f"--agree-rounds must be in 0..{MAX_AGREE_ROUNDS}, not {self.agree_rounds}"
            )
        for name in ("exit_at_round", "stop_at_round"):
            value = getattr(self, name)
            if value is not None and value < 0:
                raise ConfigError(f"--{name.replace('_', '-')} must be >= 0, not {value}")
        for rule in self.drop:
            if rule.sender not in self.neighbors:
                raise ConfigError(f"--drop names {rule.sender!r}, which is not a neighbour")
        return self

    def to_argv(self) -> list[str]:
        """The command line that `parse_args` turns back into this config: the one writer
        of an agent's flags (the orchestrator builds every robot's argv with it). Options
        at their default are left out; floats are written with ``repr`` (exact)."""
        default = AgentConfig()
        argv: list[str] = []
        for f in fields(self):
            value = getattr(self, f.name)
            if value == getattr(default, f.name) and f.name not in _ALWAYS:
                continue
            flag = "--" + f.name.replace("_", "-")
            if f.name == "neighbors":
                argv += [flag, ",".join(value)]
            elif f.name in ("listen", "connect"):
                for endpoint in value:
                    argv += [flag, endpoint]
            elif f.name == "drop":
                for rule in value:
                    argv += [flag, rule.to_text()]
            elif f.name == "delay_ms":
                argv += [flag, value.to_text()]
            elif f.name == "multicast_scouting":
                argv.append(flag if value else "--no-multicast-scouting")
            elif f.name == "autostart":
                argv.append(flag)
            elif isinstance(value, float):
                argv += [flag, repr(value)]
            else:
                argv += [flag, str(value)]
        return argv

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


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> Any:  # one line, no usage dump
        raise ConfigError(message)


def _id_list(text: str) -> tuple[str, ...]:
    return tuple(x.strip() for x in text.split(",") if x.strip())


def build_parser() -> argparse.ArgumentParser:
    """The argparse parser; every flag defaults to 'not given' so the file can fill it."""
    p = _Parser(
        prog="gnn-agent",
        description="One robot: exchange states with its neighbours over Zenoh for T rounds "
        "and estimate lambda_2 with the exported gated GNN (see docs/protocol.md).",
        argument_default=argparse.SUPPRESS,
    )
    helps = {f.name: f.metadata["help"] for f in fields(AgentConfig)}
    defaults = AgentConfig()

    def h(name: str) -> str:
        d = getattr(defaults, name)
        return helps[name] + ("" if d in ("", (), None) else f" (default: {d})")

    p.add_argument("--robot-config", metavar="FILE", help="JSON file holding any of these keys")
    p.add_argument("--id", help=h("id"))
    p.add_argument("--neighbors", type=_id_list, metavar="A,B,...", help=h("neighbors"))
    p.add_argument("--weights", metavar="FILE", help=h("weights"))
    p.add_argument("--run-id", help=h("run_id"))
    p.add_argument("--log", metavar="FILE", help=h("log"))
    z = p.add_argument_group("zenoh")
    z.add_argument("--mode", choices=MODES, help=h("mode"))
    z.add_argument("-l", "--listen", action="append", metavar="ENDPOINT", help=h("listen"))
    z.add_argument("-e", "--connect", action="append", metavar="ENDPOINT", help=h("connect"))
    z.add_argument("-c", "--config", metavar="FILE", help=h("config"))
    z.add_argument(
        "--multicast-scouting",
        action=argparse.BooleanOptionalAction,
        help=helps["multicast_scouting"] + " (default: off)",
    )
    z.add_argument("--lease-ms", type=int, help=h("lease_ms"))
    r = p.add_argument_group("rounds")
    r.add_argument("--round-timeout-ms", type=float, help=h("round_timeout_ms"))
    r.add_argument("--period-ms", type=float, help=h("period_ms"))
    r.add_argument("--ready-timeout-s", type=float, help=h("ready_timeout_s"))
    r.add_argument("--autostart", action="store_true", help=helps["autostart"])
    r.add_argument("--agree-rounds", type=int, metavar="K", help=h("agree_rounds"))
    r.add_argument("--parent-pid", type=int, metavar="PID", help=h("parent_pid"))
    f = p.add_argument_group("fault hooks")
    f.add_argument("--exit-at-round", type=int, metavar="R", help=h("exit_at_round"))
    f.add_argument("--stop-at-round", type=int, metavar="R", help=h("stop_at_round"))
    f.add_argument("--delay-ms", type=_delay, metavar="D[:R0[:R1]]", help=h("delay_ms"))
    f.add_argument("--delay-jitter-ms", type=float, metavar="J", help=h("delay_jitter_ms"))
    f.add_argument("--drop", action="append", type=_drop, metavar="FROM:P[:R0[:R1]]",
                   help=helps["drop"] + " (repeatable)")  # fmt: skip
    f.add_argument("--seed", type=int, help=h("seed"))
    return p


_TYPES: dict[str, Any] = {
    "id": str, "weights": str, "run_id": str, "log": str, "mode": str, "config": (str, type(None)),
    "multicast_scouting": bool, "lease_ms": int, "round_timeout_ms": (int, float),
    "period_ms": (int, float), "ready_timeout_s": (int, float), "autostart": bool,
    "exit_at_round": (int, type(None)), "stop_at_round": (int, type(None)),
    "delay_jitter_ms": (int, float), "seed": (int,), "agree_rounds": (int,),
    "parent_pid": (int, type(None)),
}  # fmt: skip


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
    known = {f.name for f in fields(AgentConfig)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"{path}: unknown keys {unknown}; known: {sorted(known)}")
    out: dict[str, Any] = {}
    for name, value in data.items():
        if name in ("neighbors", "listen", "connect"):
            if isinstance(value, str) and name == "neighbors":
                value = _id_list(value)
            if not isinstance(value, list | tuple) or not all(isinstance(x, str) for x in value):
                raise ConfigError(f"{path}: {name!r} must be a list of strings")
            out[name] = tuple(value)
        elif name == "delay_ms":
            if isinstance(value, bool) or not isinstance(value, int | float | str):
                raise ConfigError(f"{path}: 'delay_ms' must be a number or 'D[:R0[:R1]]'")
            try:
                out[name] = parse_delay(str(value))
            except FaultError as exc:
                raise ConfigError(f"{path}: delay_ms {exc}") from None
        elif name == "drop":
            if not isinstance(value, list) or not all(isinstance(x, str) for x in value):
                raise ConfigError(f"{path}: 'drop' must be a list of 'FROM:P[:R0[:R1]]' strings")
            try:
                out[name] = tuple(parse_drop(x) for x in value)
            except FaultError as exc:
                raise ConfigError(f"{path}: drop {exc}") from None
        else:
            want = _TYPES[name]
            bad_bool = isinstance(value, bool) and want is not bool and bool not in (want,)
            if not isinstance(value, want) or bad_bool:
                raise ConfigError(f"{path}: {name!r} has the wrong type ({type(value).__name__})")
            out[name] = value
    return out


def parse_args(argv: Sequence[str] | None = None) -> AgentConfig:
    """Flags over the robot config file over the defaults; raises ConfigError (one line)."""
    ns = vars(build_parser().parse_args(argv))
    values: dict[str, Any] = {}
    file_path = ns.pop("robot_config", None)
    if file_path is not None:
        values.update(_from_file(file_path))
    for name in ("listen", "connect", "drop"):
        if name in ns:
            ns[name] = tuple(ns[name])
    values.update(ns)
    missing = [n for n in ("id", "weights", "run_id") if not values.get(n)]
    if "neighbors" not in values:
        missing.insert(1, "neighbors")
    if missing:
        flags = ", ".join("--" + n.replace("_", "-") for n in missing)
        raise ConfigError(f"missing required option(s): {flags}")
    return replace(AgentConfig(), **values).validate()
