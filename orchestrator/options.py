"""Run options: one typed dataclass, every field declared once with `opt` (agent/config.py):
its default, one-line help, kind and choices. `add_run_options` makes the ``orchestrator
run`` flags from it, `from_namespace` the options from the parsed flags, `RunOptions.record`
the ``"options"`` of summary.json and of ``--dry-run``; `orchestrator.Team(**options)` takes
the same names. A new option is one field here."""

from __future__ import annotations

import argparse
import re
import socket
import sys
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any

from agent.config import (
    AGREE_ROUNDS,
    CLASSICAL_ROUNDS,
    CONTROLLERS,
    DURATION,
    ESTIMATORS,
    FLOOD_ROUNDS,
    IDS,
    INT,
    LEASE_MS,
    LEASE_WHY,
    MAX_AGREE_ROUNDS,
    MAX_DURATION_S,
    MAX_LEASE_MS,
    MAX_PROGRESS_EVERY,
    MIN_LEASE_MS,
    PATH,
    ROUND_TIMEOUT_MS,
    SWITCH,
    TIMEOUT,
    add_options,
    check_durations,
    check_estimator,
    check_int,
    opt,
    values_from,
)
from agent.world import MotionOptions

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
#: the general model (issue 10): trained on teams of 4-100 robots of three families
GENERAL_WEIGHTS = WEIGHTS_DIR / "general.l2w"
#: the paper's local T = 8 model: the most accurate inside its envelope (rgg, 9-11 robots)
PAPER_WEIGHTS = WEIGHTS_DIR / "local-T8.l2w"
#: what ``--weights auto`` runs a moving team with: the general model whose windows tracked
#: lambda_2 best (benchmarks/moving_goals.py, docs/orchestrator.md "Moving runs")
MOVING_WEIGHTS = WEIGHTS_DIR / "general-T4.l2w"
#: ``--controller learned``: the shipped policy (docs/policy.md)
POLICY = WEIGHTS_DIR / "policy-connectivity.l2w"
#: ``--weights auto`` (the default): the paper's local-T8 inside its training envelope (where
#: it measured best), the general model everywhere else (orchestrator/envelope.py resolve;
#: weights/README.md, `scripts/general_table.py` measures it)
AUTO = Path("auto")
SPAWNS = ("fork", "exec")
#: big teams: the lease and the round timeout grow with the team (docs/scale.md). Idle CPU
#: measured by benchmarks/idle_cpu.py: about 4-5 ms/s per robot at a 1 s lease, 1.5-1.7 at
#: 10 s, so 250 robots at 1 s idle at 60 % of this machine's two cores
LEASE_PER_ROBOT_MS = 40
#: ... and over --hosts: measured, 1,000 robots over 4 namespace hosts on two cores lost
#: their links to the router at 40 ms per robot (the router sent nothing for a lease) and
#: kept them all at 120 (docs/scale.md, "Several hosts")
HOSTS_LEASE_PER_ROBOT_MS = 120
#: a team of more robots than this puts its progress every ceil(n / PROGRESS_ROBOTS) rounds
PROGRESS_ROBOTS = 50
ROUND_TIMEOUT_PER_ROBOT_MS = 20
#: how an agent is started by default; the fork path runs exactly its entry point
AGENT_COMMAND = (sys.executable, "-m", "agent")
DEFAULT_WEIGHTS = AUTO


_DAY = " (at most a day)"


@dataclass(frozen=True)
class RunOptions:
    """How a team is run (the faults are separate: orchestrator/faults.py)."""

    weights: Path = opt(
        DEFAULT_WEIGHTS,
        "exported weights file, or auto: the paper's local-T8 inside its training envelope "
        "(9-11 robots of its degrees), the general model for every other team",
        PATH, metavar="FILE",
    )  # fmt: skip
    estimator: str = opt(
        "gnn",
        "the robots' algorithm: gnn (the weights file), classical (distributed power "
        "iteration, agent/classical.py) or flood (exact: link-state flooding and a local "
        "solve, agent/flood.py); the last two need no weights",
        choices=ESTIMATORS,
    )
    rounds: int | None = opt(
        None,
        f"--estimator classical: its rounds in all (default {CLASSICAL_ROUNDS}); --estimator "
        f"flood: its most rounds (default {FLOOD_ROUNDS}: it stops by itself once exact); a "
        "GNN's T is in its weights file (with --motion: N rounds, a multiple of T, in windows "
        "of T)",
        INT, metavar="N",
    )  # fmt: skip
    duration_s: float | None = opt(
        None,
        "with --motion or --controller, instead of --rounds: run S seconds of the world's "
        "time, S / --period-ms rounds rounded up (a GNN's up to a multiple of its T, in "
        "windows of T)",
        TIMEOUT, metavar="S",
    )  # fmt: skip
    controller: str | None = opt(
        None,
        "a team that acts (TEAM is a mission file: orchestrator mission; orchestrator/"
        "acting.py): every robot moves itself toward its goal: goal (straight) or "
        "connectivity (keeping lambda_2 up with its own estimates, agent/control.py) or "
        "learned (a policy that imitates connectivity: --policy); "
        "needs --period-ms and --rounds or --duration-s; --estimator flood (the default "
        "for it) or classical",
        choices=CONTROLLERS, metavar="KIND",
    )  # fmt: skip
    policy: Path = opt(
        POLICY, "--controller learned: the policy file (docs/policy.md)", PATH,
        metavar="FILE", shown="weights/policy-connectivity.l2w",
    )  # fmt: skip
    runs_dir: Path = opt(Path("runs"), "where runs/<run-id>/ goes", PATH, metavar="DIR")
    run_id: str | None = opt(None, "run id (default: generated)")
    period_ms: float = opt(
        0.0, "round period in ms" + _DAY + "; 0 = as fast as messages allow", DURATION,
        metavar="MS", shown="a scenario file's period_ms, else 0",
    )  # fmt: skip
    lockstep: bool = opt(
        False, "with --period-ms P (a moving team, a team that acts): a round begins when the "
        "last one ends, not on the clock; P is the world's time step only, so a state is "
        "missed only past the round timeout, however loaded the machine",
        SWITCH, shown="off",
    )  # fmt: skip
    agree_rounds: int = opt(
        AGREE_ROUNDS,
        "most agreement rounds after the T model rounds (0: none); robots stop sooner once "
        "a round teaches them nothing new",
        INT, metavar="K",
    )  # fmt: skip
    round_timeout_ms: float | None = opt(
        None,
        f"round deadline: neighbours not heard are skipped (default {ROUND_TIMEOUT_MS:g}, "
        f"or {ROUND_TIMEOUT_PER_ROBOT_MS} ms per robot for big teams)" + _DAY,
        TIMEOUT, metavar="MS",
    )  # fmt: skip
    ready_timeout_s: float | None = opt(
        None, "give up if not all ready by then (default 20 + N/2 s)" + _DAY, TIMEOUT,
        metavar="S",
    )  # fmt: skip
    run_timeout_s: float | None = opt(
        None,
        "give up on the rounds after this (default from T: 15 s + 1.5 x rounds x (round "
        "timeout + period); at most a day)",
        TIMEOUT, metavar="S",
    )  # fmt: skip
    exit_grace_s: float = opt(
        5.0, "wait this long for robots to exit after the last result" + _DAY, DURATION,
        group="shutdown", metavar="S",
    )  # fmt: skip
    int_timeout_s: float = opt(
        2.0, "SIGINT -> SIGTERM after this" + _DAY, DURATION, group="shutdown", metavar="S"
    )
    term_timeout_s: float = opt(
        2.0, "SIGTERM -> SIGKILL after this" + _DAY, DURATION, group="shutdown", metavar="S"
    )
    lease_ms: int | None = opt(
        None,
        f"zenoh lease of every process, router included: a frozen process is noticed after "
        f"about this long (default {LEASE_MS}, or {LEASE_PER_ROBOT_MS} ms per robot for big "
        f"teams, {HOSTS_LEASE_PER_ROBOT_MS} with --hosts: idle links cost CPU; "
        f"{MIN_LEASE_MS}..{MAX_LEASE_MS})",
        INT, metavar="MS",
    )  # fmt: skip
    seed: int | None = opt(
        None, "run seed (default 0): drop coins, delay jitter, random inputs", INT
    )
    progress_every: int | None = opt(
        None,
        f"robots put their round for the progress display every K rounds (0: never; "
        f"default 1, or ceil(n / {PROGRESS_ROBOTS}) for more than {PROGRESS_ROBOTS} robots: "
        "one message per robot per round the rounds do not need)",
        INT, metavar="K",
    )  # fmt: skip
    router: str | None = opt(
        None,
        "router listen endpoint, an address of this machine (default: a free loopback port)",
        metavar="ENDPOINT",
    )
    insecure: bool = opt(
        False,
        "plain tcp links, no credentials, no access control (default: mutual TLS with "
        "per-run certificates and a per-robot ACL)",
        SWITCH, shown="",
    )  # fmt: skip
    keep_credentials: bool = opt(
        False,
        "keep the run's private keys after it ends (for robots started by hand: "
        "orchestrator credentials RUN-DIR ROBOT)",
        SWITCH,
    )
    picture: bool = opt(True, "write topology.png (matplotlib)", SWITCH, shown="on")
    progress: bool = opt(
        False, "show progress on stderr", SWITCH,
        shown="on when stderr is a terminal; the Python API: off",
    )  # fmt: skip
    quiet: bool = opt(
        False, "print the summary lines only, not the per-robot table (for big teams)", SWITCH
    )
    spawn: str = opt(
        "fork",
        "how local robots start: fork (from a pre-imported zygote, milliseconds each) or "
        "exec (one fresh interpreter per robot)",
        choices=SPAWNS,
    )
    netns: bool = opt(
        False,
        "one network namespace per robot and one link per radio link, so link faults act in "
        "the network itself (root only; docs/netns.md)",
        SWITCH,
    )
    by_hand: tuple[str, ...] = opt(
        (),
        "--netns: robots the orchestrator does not start; it prints their commands (ip netns "
        "exec ...) for you to run, as on another host",
        IDS, metavar="ID[,ID...]",
    )  # fmt: skip
    hosts: Path | None = opt(
        None,
        "a hosts file: the machines the team runs on, each robot forked there by that "
        "host's worker (started through the host's launch command: ssh, ip netns exec; "
        "docs/orchestrator.md, Several hosts)",
        PATH, metavar="FILE",
    )  # fmt: skip
    # the Python API's own: test fixtures and benchmarks start other programs as agents
    agent_command: tuple[str, ...] = opt(AGENT_COMMAND, "how an agent is started", cli=False)
    agent_args: tuple[str, ...] = opt((), "extra flags passed to every agent", cli=False)
    die_with_parent: bool = opt(
        True, "agents get SIGKILL if the orchestrator dies (setpriv)", SWITCH, cli=False
    )

    @property
    def forks(self) -> bool:
        """Local robots are forked from the zygote (``--spawn fork``, the default, with the
        default agent command; a custom ``agent_command`` is always exec'd)."""
        return self.spawn == "fork" and self.agent_command == AGENT_COMMAND

    def record(self) -> dict[str, Any]:
        """Every option by field name, as JSON values (summary.json's and --dry-run's
        ``options``)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, Path):
                value = str(value)
            elif isinstance(value, tuple):
                value = list(value)
            out[f.name] = value
        return out

    def validate(self) -> RunOptions:
        """Check every value before anything starts; ValueError naming the option (one line)."""
        check_durations(self)
        check_int("agree_rounds", self.agree_rounds, 0, MAX_AGREE_ROUNDS)
        if self.lease_ms is not None:
            check_int("lease_ms", self.lease_ms, MIN_LEASE_MS, MAX_LEASE_MS, LEASE_WHY)
        if self.progress_every is not None:
            check_int("progress_every", self.progress_every, 0, MAX_PROGRESS_EVERY)
        check_estimator(self.estimator, Path(self.weights) != AUTO, self.rounds)
        if self.duration_s is not None and self.rounds is not None:
            raise ValueError("give --rounds N or --duration-s S, not both")
        if self.seed is not None and (
            isinstance(self.seed, bool) or not isinstance(self.seed, int)
        ):
            raise ValueError(f"--seed must be an integer, not {self.seed!r}")
        if self.spawn not in SPAWNS:
            raise ValueError(f"--spawn must be one of {SPAWNS}, not {self.spawn!r}")
        if self.insecure and self.keep_credentials:
            raise ValueError("--keep-credentials needs credentials: drop --insecure")
        if self.by_hand and not self.netns:
            raise ValueError(
                "--by-hand is for --netns (without it, give such robots an 'endpoint' in the "
                "topology file)"
            )
        if self.netns and self.router is not None:
            raise ValueError("--router cannot be given with --netns (the router is on the hub)")
        if self.router is not None:
            check_router(self.router)
        if self.hosts is not None:
            if self.netns:
                raise ValueError("--hosts cannot be given with --netns (one or the other)")
            if not self.forks:
                raise ValueError(
                    "--hosts forks every robot from its host's zygote: drop --spawn exec "
                    "(and a custom agent_command)"
                )
        return self

    @property
    def clock_ms(self) -> float:
        """The rounds' clock: the period, or 0 under --lockstep (rounds off the clock)."""
        return 0.0 if self.lockstep else self.period_ms

    def scaled(self, robots: int) -> RunOptions:
        """These options with the lease, round timeout and progress interval a team of
        ``robots`` gets when they were not given: max(1000 ms, 40 ms per robot; 120 with
        --hosts), max(2000 ms, 20 ms per robot), every ceil(robots / 50) rounds."""
        per_robot = HOSTS_LEASE_PER_ROBOT_MS if self.hosts is not None else LEASE_PER_ROBOT_MS
        lease = self.lease_ms or max(LEASE_MS, per_robot * robots)
        timeout = self.round_timeout_ms or float(
            max(ROUND_TIMEOUT_MS, ROUND_TIMEOUT_PER_ROBOT_MS * robots)
        )
        every = self.progress_every
        if every is None:
            every = -(-robots // PROGRESS_ROBOTS)  # ceil: 1 up to PROGRESS_ROBOTS robots
        return replace(self, lease_ms=lease, round_timeout_ms=timeout, progress_every=every)

    def ready_timeout(self, robots: int) -> float:
        return self.ready_timeout_s if self.ready_timeout_s is not None else 20.0 + 0.5 * robots

    def run_timeout(self, rounds: int, stall_ms: float, delay_ms: float) -> float:
        """The rounds' budget: ``rounds`` is T plus the agreement rounds that can run."""
        if self.run_timeout_s is not None:
            return self.run_timeout_s
        per_round = (self.round_timeout_ms or ROUND_TIMEOUT_MS) + self.period_ms + delay_ms
        derived = 15.0 + 1.5 * rounds * per_round / 1000.0 + stall_ms / 1000.0
        return min(derived, MAX_DURATION_S)


#: names that never resolve (RFC 6761): refused without asking a name server
_NEVER_RESOLVES = (".invalid", ".test", ".example")


def check_router(endpoint: str) -> None:
    """``--router``: an endpoint the router can listen on, here: ``PROTO/HOST:PORT`` with a
    port in 1..65535, a host that resolves to an address of this machine (tried by binding
    a socket to it: nothing is sent) and, for tcp and tls, a port not in use. ValueError."""
    m = re.fullmatch(
        r"(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9.-]+):([0-9]{1,5})", endpoint
    )
    if m is None:
        raise ValueError(f"--router {endpoint!r} is not an endpoint like tcp/127.0.0.1:7447")
    proto, host, port = m.group(1), m.group(2).strip("[]"), int(m.group(3))
    if not 1 <= port <= 65535:
        raise ValueError(
            f"--router {endpoint}: the port must be in 1..65535 (leave --router out for a "
            "free loopback port)"
        )
    if ("." + host.lower().rstrip(".")).endswith(_NEVER_RESOLVES):
        raise ValueError(f"--router {endpoint}: {host} does not resolve (a reserved name)")
    kind = socket.SOCK_STREAM if proto in ("tcp", "tls") else socket.SOCK_DGRAM
    try:
        infos = socket.getaddrinfo(host, port, type=kind)
    except (socket.gaierror, UnicodeError) as exc:
        why = exc.strerror if isinstance(exc, socket.gaierror) else str(exc)
        raise ValueError(f"--router {endpoint}: {host} does not resolve ({why})") from None
    in_use = False
    for family, _, _, _, addr in infos:
        with socket.socket(family, kind) as sock:
            try:
                sock.bind((addr[0], 0))  # an address of this machine?
            except OSError:
                continue
        with socket.socket(family, kind) as sock:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind(addr)
            except OSError:
                in_use = True
                continue
        return
    if in_use:
        raise ValueError(f"--router {endpoint}: port {port} is in use on {host}")
    raise ValueError(
        f"--router {endpoint}: {host} is not an address of this machine (the router listens "
        "here: give one of its addresses, or leave --router out)"
    )


def add_run_options(parser: argparse.ArgumentParser) -> None:
    """The ``orchestrator run`` flags of every `RunOptions` field (agent/config.py
    add_options); a flag not given is absent from the parsed namespace."""
    add_options(parser, RunOptions)


def add_motion_options(parser: argparse.ArgumentParser) -> None:
    """The motion flags, one per agent/world.py `MotionOptions` field (``orchestrator
    motion``; declared there once, for every command that moves a team)."""
    add_options(parser, MotionOptions)


def motion_values(ns: argparse.Namespace | dict[str, Any]) -> MotionOptions:
    """The `MotionOptions` of a namespace parsed by `add_motion_options`, checked: a flag
    given for another model than ``--motion``'s is a one-line MotionError."""
    given = values_from(ns, MotionOptions)
    return replace(MotionOptions(), **given).validate(given)


def run_values(ns: argparse.Namespace | dict[str, Any], **defaults: Any) -> dict[str, Any]:
    """The options given in a namespace parsed by `add_run_options`, over ``defaults``
    (what applies when a flag is not given: a scenario's period): keyword arguments of
    ``RunOptions`` and of `orchestrator.Team`."""
    return {**defaults, **values_from(ns, RunOptions)}
