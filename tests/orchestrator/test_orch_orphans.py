"""No agent outlives its orchestrator: SIGKILL or SIGINT it at random moments of a run.

Small teams, the signal aimed at the spawn window (the orchestrator is still starting
agents); agents are found by PID through the GNNL2_ORCHESTRATOR mark in their environment
(never by name), on both spawn paths.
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
    """Live processes the orchestrator started (agents, forked or exec'd, and the zygote):
    it marks them GNNL2_ORCHESTRATOR=<its pid> in their environment."""
    found = []
    mark = f"GNNL2_ORCHESTRATOR={orchestrator}".encode()
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            environ = (entry / "environ").read_bytes().split(b"\0")
            zombie = (entry / "stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
        except OSError:
            continue
        if mark in environ and not zombie:
            found.append(int(entry.name))
    return found


def no_agents_of(orchestrator: int) -> bool:
    return not agents_of(orchestrator)


@pytest.mark.parametrize(
    ("sig", "spawn"),
    [(signal.SIGKILL, "fork"), (signal.SIGINT, "fork"), (signal.SIGKILL, "exec")],
    ids=["SIGKILL", "SIGINT", "SIGKILL-exec"],
)
def test_no_agent_is_left_3_s_after_the_orchestrator_is_signalled(
    tmp_path: Path, weights4: Path, sig: signal.Signals, spawn: str
) -> None:
    topo = tmp_path / "line3.txt"
    topo.write_text("0 1\n1 2\n")
    rng = random.Random(int(sig))
    left: list[tuple[int, list[int]]] = []
    for i in range(20):
        proc = subprocess.Popen(
            [sys.executable, "-m", "orchestrator", "run", str(topo), "--weights", str(weights4),
             "--runs-dir", str(tmp_path / "runs"), "--run-id", f"o{i}", "--no-picture",
             "--agree-rounds", "0", "--spawn", spawn],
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
