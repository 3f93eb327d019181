"""Run options: one typed dataclass, every field with a default and a one-line help."""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from agent.config import AGREE_ROUNDS

WEIGHTS_DIR = Path(__file__).resolve().parents[1] / "weights"
#: the general model (issue 10): trained on teams of 4-100 robots of three families
GENERAL_WEIGHTS = WEIGHTS_DIR / "general.l2w"
#: the paper's local T = 8 model: the most accurate inside its envelope (rgg, 9-11 robots)
PAPER_WEIGHTS = WEIGHTS_DIR / "local-T8.l2w"
#: ``--weights auto`` (the default): the first of these whose training envelope holds the
#: team (orchestrator/envelope.py), else the last
AUTO_ORDER = (PAPER_WEIGHTS, GENERAL_WEIGHTS)
AUTO = Path("auto")
DEFAULT_WEIGHTS = AUTO


@dataclass(frozen=True)
class RunOptions:
    """How a team is run (the faults are separate: orchestrator/faults.py)."""

    weights: Path = field(
        default=DEFAULT_WEIGHTS,
        metadata={
            "help": "exported weights file, or auto: the paper's local-T8 for a team inside "
            "its training envelope, else the general model"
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
    round_timeout_ms: float = field(
        default=2000.0, metadata={"help": "round deadline: neighbours not heard are skipped"}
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
    lease_ms: int = field(default=1000, metadata={"help": "zenoh lease of every process"})
    seed: int | None = field(
        default=None, metadata={"help": "seed of the drop coin flips and the delay jitter"}
    )
    router: str | None = field(
        default=None, metadata={"help": "router listen endpoint (default: a free loopback port)"}
    )
    picture: bool = field(default=True, metadata={"help": "write topology.png (matplotlib)"})
    progress: bool = field(default=False, metadata={"help": "show progress on stderr"})
    agent_command: tuple[str, ...] = field(
        default=(sys.executable, "-m", "agent"), metadata={"help": "how an agent is started"}
    )
    agent_args: tuple[str, ...] = field(
        default=(), metadata={"help": "extra flags passed to every agent"}
    )
    die_with_parent: bool = field(
        default=True, metadata={"help": "agents get SIGKILL if the orchestrator dies (setpriv)"}
    )

    def ready_timeout(self, robots: int) -> float:
        return self.ready_timeout_s if self.ready_timeout_s is not None else 20.0 + 0.5 * robots

    def run_timeout(self, rounds: int, stall_ms: float, delay_ms: float) -> float:
        """The rounds' budget: ``rounds`` is T plus the agreement rounds that can run."""
        if self.run_timeout_s is not None:
            return self.run_timeout_s
        per_round = self.round_timeout_ms + self.period_ms + delay_ms
        return 15.0 + 1.5 * rounds * per_round / 1000.0 + stall_ms / 1000.0
