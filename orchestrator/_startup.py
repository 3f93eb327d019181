"""The CLI's start-up: a Ctrl-C or SIGTERM before the run exists ends it in one line (130).

Imported first by orchestrator/__init__.py. Only for the command line (``orchestrator ...``,
``python -m orchestrator ...``; never for an import from Python, a test or a notebook): during
the imports and the checks a SIGINT or SIGTERM writes one line to stderr and exits 130, with
nothing started; `cmd_run` (orchestrator/__main__.py) installs the run's own handling once the
run exists. The interpreter's own start-up, before this module runs, is out of its reach.
"""

from __future__ import annotations

import os
import signal
import sys


def _interrupted(signum: int, frame: object) -> None:
    os.write(2, b"orchestrator: interrupted before the run began: nothing started\n")
    os._exit(130)


def is_cli(argv: list[str]) -> bool:
    """``argv`` (sys.orig_argv) runs the orchestrator's command line."""
    return argv[1:3] == ["-m", "orchestrator"] or (
        len(argv) > 1 and os.path.basename(argv[1]) == "orchestrator"
    )


if is_cli(list(getattr(sys, "orig_argv", []))):
    for _sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_sig, _interrupted)
