"""Run options: one typed dataclass, every field with a default and a one-line help."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from agent.config import (
    AGREE_ROUNDS,
    CLASSICAL_ROUNDS,
    ESTIMATORS,
    FLOOD_ROUNDS,
    LEASE_MS,
    MAX_AGREE_ROUNDS,
    MAX_ROUNDS,
    ROUND_ESTIMATORS,
    ROUND_TIMEOUT_MS,
)

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
#: the general model (issue 10): trained on teams of 4-100 robots of three families
GENERAL_WEIGHTS = WEIGHTS_DIR / "general.l2w"
#: the paper's local T = 8 model: the most accurate inside its envelope (rgg, 9-11 robots)
PAPER_WEIGHTS = WEIGHTS_DIR / "local-T8.l2w"
#: ``--weights auto`` (the default): the paper's local-T8 inside its training envelope (where
#: it measured best), the general model everywhere else (orchestrator/envelope.py resolve;
#: weights/README.md, `scripts/general_table.py` measures it)
AUTO = Path("auto")
SPAWNS = ("fork", "exec")
#: big teams: the lease and the round timeout grow with the team (docs/scale.md). Idle CPU
#: measured by benchmarks/idle_cpu.py: about 4-5 ms/s per robot at a 1 s lease, 1.5-1.7 at
#: 10 s, so 250 robots at 1 s idle at 60 % of this machine's two cores
LEASE_PER_ROBOT_MS = 40
#: a team of more robots than this puts its progress every ceil(n / PROGRESS_ROBOTS) rounds
PROGRESS_ROBOTS = 50
ROUND_TIMEOUT_PER_ROBOT_MS = 20
#: how an agent is started by default; the fork path runs exactly its entry point
AGENT_COMMAND = (sys.executable, "-m", "agent")
DEFAULT_WEIGHTS = AUTO


@dataclass(frozen=True)
class RunOptions:
    """How a team is run (the faults are separate: orchestrator/faults.py)."""

    weights: Path = field(
        default=DEFAULT_WEIGHTS,
        metadata={
            "help": "exported weights file, or auto: the paper's local-T8 inside its training "
            "envelope (9-11 robots of its degrees), the general model for every other team"
        },
    )
    estimator: str = field(
        default="gnn",
        metadata={
            "help": "the robots' algorithm: gnn (the weights file), classical (distributed "
            "power iteration, agent/classical.py) or flood (exact: link-state flooding and a "
            "local solve, agent/flood.py); the last two need no weights"
        },
    )
    rounds: int | None = field(
        default=None,
        metadata={
            "help": f"--estimator classical: its rounds in all (default {CLASSICAL_ROUNDS}); "
            f"--estimator flood: its most rounds (default {FLOOD_ROUNDS}: it stops by itself "
            "once exact); a GNN's T is in its weights file"
        },
    )
    runs_dir: Path = field(default=Path("runs"), metadata={"help": "where runs/<run-id>/ goes"})
    run_id: str | None = field(default=None, metadata={"help": "run id (default: generated)"})
    period_ms: float = field(
        default=0.0, metadata={"help": "round period in ms; 0 = as fast as messages allow"}
    )
    agree_rounds: int = field(
        default=AGREE_ROUNDS,
        metadata={
            "help": "most agreement rounds after the T model rounds (0: none); robots stop "
            "sooner once a round teaches them nothing new"
        },
    )
    round_timeout_ms: float | None = field(
        default=None,
        metadata={
            "help": f"round deadline: neighbours not heard are skipped (default "
            f"{ROUND_TIMEOUT_MS:g}, or {ROUND_TIMEOUT_PER_ROBOT_MS} ms per robot for big teams)"
        },
    )
    ready_timeout_s: float | None = field(
        default=None, metadata={"help": "give up if not all ready by then (default 20 + N/2 s)"}
    )
    run_timeout_s: float | None = field(
        default=None, metadata={"help": "give up on the rounds after this (default from T)"}
    )
    exit_grace_s: float = field(
        default=5.0, metadata={"help": "wait this long for robots to exit after the last result"}
    )
    int_timeout_s: float = field(default=2.0, metadata={"help": "SIGINT -> SIGTERM after this"})
    term_timeout_s: float = field(default=2.0, metadata={"help": "SIGTERM -> SIGKILL after this"})
    lease_ms: int | None = field(
        default=None,
        metadata={
            "help": f"zenoh lease of every process, router included: a frozen process is "
            f"noticed after about this long (default {LEASE_MS}, or {LEASE_PER_ROBOT_MS} ms "
            "per robot for big teams: idle links cost CPU)"
        },
    )
    seed: int | None = field(
        default=None,
        metadata={"help": "run seed (default 0): drop coins, delay jitter, random inputs"},
    )
    progress_every: int | None = field(
        default=None,
        metadata={
            "help": f"robots put their round for the progress display every K rounds (0: "
            f"never; default 1, or ceil(n / {PROGRESS_ROBOTS}) for more than "
            f"{PROGRESS_ROBOTS} robots: one message per robot per round the rounds do "
            "not need)"
        },
    )
    router: str | None = field(
        default=None, metadata={"help": "router listen endpoint (default: a free loopback port)"}
    )
    insecure: bool = field(
        default=False,
        metadata={
            "help": "plain tcp links, no credentials, no access control (default: mutual TLS "
            "with per-run certificates and a per-robot ACL)"
        },
    )
    keep_credentials: bool = field(
        default=False,
        metadata={
            "help": "keep the run's private keys after it ends (for robots started by hand: "
            "orchestrator credentials RUN-DIR ROBOT)"
        },
    )
    picture: bool = field(default=True, metadata={"help": "write topology.png (matplotlib)"})
    progress: bool = field(default=False, metadata={"help": "show progress on stderr"})
    agent_command: tuple[str, ...] = field(
        default=AGENT_COMMAND, metadata={"help": "how an agent is started"}
    )
    agent_args: tuple[str, ...] = field(
        default=(), metadata={"help": "extra flags passed to every agent"}
    )
    spawn: str = field(
        default="fork",
        metadata={
            "help": "how local robots start: fork (from a pre-imported zygote, milliseconds "
            "each) or exec (one fresh interpreter per robot)"
        },
    )
    netns: bool = field(
        default=False,
        metadata={
            "help": "one network namespace per robot and one link per radio link, so link "
            "faults act in the network itself (root only; docs/netns.md)"
        },
    )
    by_hand: tuple[str, ...] = field(
        default=(),
        metadata={
            "help": "--netns: robots the orchestrator does not start; it prints their "
            "commands (ip netns exec ...) for you to run, as on another host"
        },
    )
    die_with_parent: bool = field(
        default=True, metadata={"help": "agents get SIGKILL if the orchestrator dies (setpriv)"}
    )

    def validate(self) -> RunOptions:
        """Check every value before anything starts; ValueError naming the option (one line)."""
        import math
        import re

        def flag(name: str) -> str:
            return "--" + name.replace("_", "-")

        for name, positive in (
            ("round_timeout_ms", True),
            ("period_ms", False),
            ("ready_timeout_s", True),
            ("run_timeout_s", True),
            ("exit_grace_s", False),
            ("int_timeout_s", False),
            ("term_timeout_s", False),
        ):
            value = getattr(self, name)
            if value is None:
                continue
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"{flag(name)} must be a number, not {value!r}")
            if not math.isfinite(value) or value < 0 or (positive and value == 0):
                want = "> 0" if positive else ">= 0"
                raise ValueError(f"{flag(name)} must be a finite number {want}, not {value}")
        for name, lo, hi in (
            ("agree_rounds", 0, MAX_AGREE_ROUNDS),
            ("lease_ms", 1, 3_600_000),
            ("progress_every", 0, 1_000_000),
        ):
            value = getattr(self, name)
            if value is None and name != "agree_rounds":
                continue
            if isinstance(value, bool) or not isinstance(value, int) or not lo <= value <= hi:
                raise ValueError(f"{flag(name)} must be an integer in {lo}..{hi}, not {value!r}")
        if self.estimator not in ESTIMATORS:
            raise ValueError(f"--estimator must be one of {ESTIMATORS}, not {self.estimator!r}")
        if self.estimator in ROUND_ESTIMATORS and Path(self.weights) != AUTO:
            raise ValueError(
                f"--weights is for --estimator gnn ({self.estimator} needs no weights)"
            )
        if self.rounds is not None:
            if self.estimator not in ROUND_ESTIMATORS:
                raise ValueError(
                    "--rounds is for --estimator classical or flood (a GNN's T is in its "
                    "weights file)"
                )
            r = self.rounds
            if isinstance(r, bool) or not isinstance(r, int):
                raise ValueError(f"--rounds must be an integer, not {r!r}")
            least = ROUND_ESTIMATORS[self.estimator]
            if not least <= r <= MAX_ROUNDS:
                raise ValueError(f"--rounds must be in {least}..{MAX_ROUNDS}, not {r}")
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
        if self.router is not None and not re.fullmatch(
            r"(tcp|udp|tls|quic)/(\[[0-9A-Fa-f:]+\]|[A-Za-z0-9.-]+):[0-9]{1,5}", self.router
        ):
            raise ValueError(f"--router {self.router!r} is not an endpoint like tcp/127.0.0.1:7447")
        return self

    def scaled(self, robots: int) -> RunOptions:
        """These options with the lease, round timeout and progress interval a team of
        ``robots`` gets when they were not given: max(1000 ms, 40 ms per robot), max(2000 ms,
        20 ms per robot), every ceil(robots / 50) rounds."""
        from dataclasses import replace

        lease = self.lease_ms or max(LEASE_MS, LEASE_PER_ROBOT_MS * robots)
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
        return 15.0 + 1.5 * rounds * per_round / 1000.0 + stall_ms / 1000.0
