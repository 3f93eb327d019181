"""Ctrl-C at the awkward moments, on the real CLI: while the robots start (exec and fork), before
the run exists, and a second one while the picture is drawn. Each ends cleanly: no traceback,
every robot `interrupted`, every robot log that was opened closed by a final record."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S

from orchestrator.generate import random_geometric
from orchestrator.procstate import is_alive
from orchestrator.testing import poll_for


def cli(*args: str) -> subprocess.Popen[str]:
    argv = [sys.executable, "-m", "orchestrator", *args]
    return subprocess.Popen(
        argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def finish(proc: subprocess.Popen[str]) -> tuple[str, str]:
    """The CLI's output once it ended (killed by PID if the test failed first)."""
    try:
        return proc.communicate(timeout=WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=WAIT_S)


def catches_sigterm(pid: int) -> bool:
    """The process has a SIGTERM handler (Python has none of its own: ours is installed)."""
    try:
        with open(f"/proc/{pid}/status") as fh:
            mask = next(ln for ln in fh if ln.startswith("SigCgt:")).split()[1]
    except (OSError, StopIteration):
        return False
    return bool(int(mask, 16) >> (signal.SIGTERM - 1) & 1)


def going(logs: Path) -> bool:
    return any('"type":"go"' in p.read_text() for p in logs.glob("*.jsonl"))


def records(log: Path) -> list[dict]:
    return [json.loads(line) for line in log.read_text().splitlines() if line.strip()]


@pytest.mark.parametrize(
    ("spawn", "until"),
    # every robot spawned, the last ones still starting their interpreters (exec) or
    # forked (fork); or (exec) the first log open: that robot is importing zenoh
    [("exec", "*.out"), ("fork", "*.out"), ("exec", "*.jsonl")],
)
def test_a_ctrl_c_while_the_robots_start_ends_every_robot_cleanly(
    tmp_path: Path, weights4: Path, spawn: str, until: str
) -> None:
    topo = tmp_path / "team.json"
    random_geometric(12, 0.45, seed=25).write(topo)
    runs = tmp_path / "runs"
    proc = cli(
        "run", str(topo), "--spawn", spawn, "--period-ms", "200", "--weights", str(weights4),
        "--runs-dir", str(runs), "--run-id", "int", "--insecure", "--no-picture",
        "--no-progress",
    )  # fmt: skip
    robots = runs / "int" / "robots"
    want = 12 if until == "*.out" else 1
    try:
        poll_for(lambda: len(list(robots.glob(until))) >= want, WAIT_S, what="the spawn")
        os.kill(proc.pid, signal.SIGINT)
    finally:
        out, err = finish(proc)
    assert proc.returncode == 130, err
    assert "Traceback" not in out + err
    summary = json.loads((runs / "int" / "summary.json").read_text())
    assert summary["status"] == "interrupted"
    assert {r["status"] for r in summary["robots"].values()} == {"interrupted"}
    for path in robots.glob("*.out"):  # what each robot printed: nothing
        assert path.read_text() == "", path
    for log in robots.glob("*.jsonl"):  # a robot that opened its log closed it
        recs = records(log)
        assert recs and recs[-1]["type"] == "final", log
    assert not [r["pid"] for r in summary["robots"].values() if r["pid"] and is_alive(r["pid"])]


def test_a_ctrl_c_before_the_run_exists_is_one_line(tmp_path: Path) -> None:
    """Between the CLI's own SIGTERM handler (set first thing by orchestrator/_startup.py) and
    the run directory (made once every input is checked): one line, exit 130. A try whose
    signal could have come later (the run directory already there) is run again."""
    for attempt in range(5):
        runs = tmp_path / f"runs{attempt}"
        proc = cli("run", "topologies/rgg10.json", "--runs-dir", str(runs), "--no-picture")
        try:
            poll_for(lambda p=proc: catches_sigterm(p.pid), WAIT_S, what="the CLI's handler")
            early = not runs.exists()
            os.kill(proc.pid, signal.SIGINT)
        finally:
            out, err = finish(proc)
        assert "Traceback" not in err
        if early:
            break
    assert early, "the run directory was there before every signal"
    assert proc.returncode == 130 and out == ""
    assert err.splitlines()[-1] == "orchestrator: interrupted before the run began: nothing started"
    assert not any(runs.glob("*/summary.json"))


@pytest.mark.slow
def test_a_second_ctrl_c_while_the_run_ends_loses_nothing(tmp_path: Path, weights4: Path) -> None:
    """The first Ctrl-C stops the run; a second one, sent while the orchestrator stops the
    team, draws the picture and writes summary.json (signals are ignored there: the ending is
    bounded), cuts none of it: no traceback, the picture and the summary both written, the
    report printed, exit 130."""
    runs = tmp_path / "runs"
    run_dir = runs / "pic"
    proc = cli(
        "run", "topologies/ring10.json", "--weights", str(weights4), "--runs-dir",
        str(runs), "--run-id", "pic", "--period-ms", "10000", "--insecure", "--no-progress",
    )  # fmt: skip
    try:
        logs = run_dir / "robots"
        poll_for(lambda d=logs: going(d), WAIT_S, what="round 0")
        os.kill(proc.pid, signal.SIGINT)
        os.kill(proc.pid, signal.SIGINT)  # before summary.json: the ending is under way
        second_early = not (run_dir / "summary.json").exists()
    finally:
        out, err = finish(proc)
    assert second_early
    assert "Traceback" not in err and proc.returncode == 130, err
    assert json.loads((run_dir / "summary.json").read_text())["status"] == "interrupted"
    assert (run_dir / "topology.png").exists()
    assert "status: interrupted" in out
