"""No agent outlives its orchestrator: SIGKILL or SIGINT it at random moments of a run.

Small teams, the signal aimed at the spawn window (the orchestrator is still starting
agents); agents are found by PID through their ``--parent-pid`` argument (never by name).
"""

from __future__ import annotations

import functools
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO

from orchestrator.testing import poll_for


def agents_of(orchestrator: int) -> list[int]:
    """Live processes started with ``--parent-pid <orchestrator>``."""
    found = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            args = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--parent-pid" in args:
            at = args.index(b"--parent-pid")
            if at + 1 < len(args) and args[at + 1] == str(orchestrator).encode():
                found.append(int(entry.name))
    return found


def no_agents_of(orchestrator: int) -> bool:
    return not agents_of(orchestrator)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGINT], ids=["SIGKILL", "SIGINT"])
def test_no_agent_is_left_3_s_after_the_orchestrator_is_signalled(
    tmp_path: Path, weights4: Path, sig: signal.Signals
) -> None:
    topo = tmp_path / "line3.txt"
    topo.write_text("0 1\n1 2\n")
    rng = random.Random(int(sig))
    left: list[tuple[int, list[int]]] = []
    for i in range(20):
        proc = subprocess.Popen(
            [sys.executable, "-m", "orchestrator", "run", str(topo), "--weights", str(weights4),
             "--runs-dir", str(tmp_path / "runs"), "--run-id", f"o{i}", "--no-picture",
             "--agree-rounds", "0"],
            cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )  # fmt: skip
        try:
            time.sleep(rng.uniform(0.3, 1.2))  # deliberate: a random moment, aimed at spawning
            os.kill(proc.pid, sig)
            proc.wait(60)
            try:
                poll_for(functools.partial(no_agents_of, proc.pid), 3.0, 0.05, "agents to end")
            except AssertionError:
                left.append((i, agents_of(proc.pid)))
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait()
            for pid in agents_of(proc.pid):
                os.kill(pid, signal.SIGKILL)
    assert left == [], f"agents alive 3 s after the orchestrator got {sig.name}: {left}"
