"""No agent outlives its orchestrator: SIGKILL or SIGINT it while it spawns and while it runs.

The signal goes at a condition, not at a guessed moment: "spawning" is the first process the
orchestrator starts (the zygote on the fork path, the first agent on the exec path) while
the rest of an 8-robot team is still to come; "running" is every robot's log holding its
start record. Agents are found by PID through the GNNL2_ORCHESTRATOR mark in their
environment (never by name), on both spawn paths.
"""

from __future__ import annotations

import functools
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S

from orchestrator.testing import poll_for

ROBOTS = 8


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


def all_started(robots: Path) -> bool:
    """Every robot's log holds its start record (each agent is up, at its ready barrier)."""
    for i in range(ROBOTS):
        try:
            first = (robots / f"{i}.jsonl").read_text().split("\n", 1)[0]
            if json.loads(first).get("type") != "start":
                return False
        except (OSError, ValueError):
            return False
    return True


@pytest.mark.parametrize("moment", ["spawning", "running"])
@pytest.mark.parametrize(
    ("sig", "spawn"),
    [(signal.SIGKILL, "fork"), (signal.SIGINT, "fork"), (signal.SIGKILL, "exec")],
    ids=["SIGKILL", "SIGINT", "SIGKILL-exec"],
)
def test_no_agent_outlives_the_orchestrator(
    tmp_path: Path, weights4: Path, sig: signal.Signals, spawn: str, moment: str
) -> None:
    topo = tmp_path / "line.txt"
    topo.write_text("".join(f"{i} {i + 1}\n" for i in range(ROBOTS - 1)))
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", str(topo), "--weights", str(weights4),
         "--runs-dir", str(runs), "--run-id", "o1", "--no-picture", "--agree-rounds", "0",
         "--spawn", spawn, "--period-ms", "60000", "--ready-timeout-s", "600"],
        cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        if moment == "spawning":  # the orchestrator's first child: the team is on its way
            poll_for(functools.partial(agents_of, proc.pid), WAIT_S, 0.002, "a first agent")
        else:
            poll_for(functools.partial(all_started, runs / "o1" / "robots"), WAIT_S, 0.02)
        # the run is still on: 60 s rounds and a 10 min ready timeout, so within the waits
        # below no robot ends by itself, only by the no-orphan rule
        assert proc.poll() is None
        os.kill(proc.pid, sig)
        proc.wait(WAIT_S)
        # generous: what is checked is that they end, not how fast
        poll_for(functools.partial(no_agents_of, proc.pid), WAIT_S, 0.05, "agents to end")
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        for pid in agents_of(proc.pid):
            os.kill(pid, signal.SIGKILL)
