"""Never hangs, never leaks: Ctrl-C, SIGTERM, a SIGKILLed orchestrator, teams never ready."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S, child_command

from orchestrator.generate import ring
from orchestrator.testing import TeamFactory, poll_for


def pids_with(run_id: str) -> list[int]:
    """PIDs of the processes of run ``run_id`` (agents, forked or exec'd, and the zygote: the
    orchestrator marks them GNNL2_RUN=<run id>), not this one and not the orchestrator."""
    found = []
    mark = f"GNNL2_RUN={run_id}".encode()
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/environ", "rb") as fh:
                environ = fh.read().split(b"\0")
            with open(f"/proc/{entry}/stat") as fh:
                zombie = fh.read().rsplit(")", 1)[1].split()[0] == "Z"
        except OSError:
            continue
        if mark in environ and not zombie:
            found.append(int(entry))
    return found


def started(runs: Path, run_id: str, n: int) -> bool:
    logs = list((runs / run_id / "robots").glob("*.jsonl"))
    return len(logs) == n and all('"type":"go"' in p.read_text() for p in logs)


# A round period long enough that the team is still mid-run when the test's signal lands,
# however slowly the poll for "go" runs on a loaded machine: at 1 s (T = 4, about 4 s of
# rounds) a SIGINT once arrived after the last round, while the orchestrator was already
# writing the summary (signals ignored there by design), and it exited 0.
SLOW_PERIOD_MS = "10000"


def orchestrator_cli(weights: Path, runs: Path, run_id: str, *extra: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "orchestrator", "run", str(REPO / "topologies/ring10.json")]
    argv += ["--weights", str(weights), "--runs-dir", str(runs), "--run-id", run_id]
    argv += ["--no-picture", "--no-progress", *extra]
    return subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def end(proc: subprocess.Popen, run_id: str) -> None:
    """End the orchestrator and anything of this run by PID, whatever the test did."""
    if proc.poll() is None:
        proc.kill()
    proc.communicate(timeout=WAIT_S)
    for pid in pids_with(run_id):
        os.kill(pid, signal.SIGKILL)


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_ctrl_c_or_sigterm_stops_the_team_and_still_writes_the_summary(
    tmp_path: Path, weights4: Path, sig: signal.Signals
) -> None:
    run_id = f"stop-{sig.name}-{os.getpid()}"
    proc = orchestrator_cli(weights4, tmp_path, run_id, "--period-ms", SLOW_PERIOD_MS)
    try:
        poll_for(lambda: started(tmp_path, run_id, 10), WAIT_S, what="the rounds to start")
        assert proc.poll() is None
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 130, err.decode()
        summary = json.loads((tmp_path / run_id / "summary.json").read_text())
        assert summary["status"] == "interrupted" and summary["exit_status"] == 130
        assert {r["status"] for r in summary["robots"].values()} == {"interrupted"}
        # SIGINT first; a robot slow to close (loaded machine) may need the SIGTERM
        assert {r["stopped_by"] for r in summary["robots"].values()} <= {"SIGINT", "SIGTERM"}
        assert "status: interrupted" in out.decode()
        assert pids_with(run_id) == [], "agent processes outlived the orchestrator"
    finally:
        end(proc, run_id)


@pytest.mark.parametrize("spawn", ["fork", "exec"])
@pytest.mark.slow
def test_a_sigkilled_orchestrator_takes_its_agents_with_it(
    tmp_path: Path, weights4: Path, spawn: str
) -> None:
    run_id = f"sigkill-{spawn}-{os.getpid()}"
    proc = orchestrator_cli(
        weights4, tmp_path, run_id, "--period-ms", SLOW_PERIOD_MS, "--spawn", spawn
    )
    try:
        poll_for(lambda: started(tmp_path, run_id, 10), WAIT_S, what="the rounds to start")
        # ten agents, and with fork the zygote (setpriv's own process is replaced by exec)
        assert len(pids_with(run_id)) == 10 + (spawn == "fork")
        proc.kill()
        proc.communicate(timeout=WAIT_S)
        poll_for(lambda: pids_with(run_id) == [], WAIT_S, what="the agents to die")
    finally:
        end(proc, run_id)


def test_agents_that_die_before_ready_end_the_run_at_once(team: TeamFactory) -> None:
    crash = tuple(child_command("misbehave", "--exit-code", "1"))
    t0 = time.monotonic()
    summary = team(ring(4), agent_command=crash, picture=False).run()
    assert time.monotonic() - t0 < WAIT_S / 2
    assert summary.status == "not-ready" and summary.exit_status == 3
    assert set(summary.statuses().values()) == {"not-ready"}
    # the first exit ends the wait; robots still starting are stopped, not waited for
    assert 1 in {r["exit_code"] for r in summary.robots.values()}


@pytest.mark.parametrize(("ignore", "stopped_by"), [("", "SIGINT"), ("INT,TERM", "SIGKILL")])
@pytest.mark.slow
def test_agents_that_never_become_ready_are_stopped_after_the_deadline(
    team: TeamFactory, ignore: str, stopped_by: str
) -> None:
    hang = tuple(child_command("misbehave", "--ignore", ignore))
    # 3 s: long enough for the child to set its signal dispositions even on a loaded machine
    opts = {"ready_timeout_s": 3.0, "int_timeout_s": 1.0, "term_timeout_s": 1.0}
    summary = team(ring(3), agent_command=hang, picture=False, **opts).run()
    assert summary.status == "not-ready" and summary.exit_status == 3
    assert {r["stopped_by"] for r in summary.robots.values()} == {stopped_by}
    assert summary["leftover_pids"] == []


def test_robots_dying_mid_run_without_a_fault_fail_the_run(team: TeamFactory) -> None:
    summary = team(ring(4), agent_args=("--exit-at-round", "1"), picture=False).run()
    assert summary.status == "failed" and summary.exit_status == 1
    assert set(summary.statuses().values()) == {"crashed"}
    assert all(r["exit_signal"] == "SIGKILL" for r in summary.robots.values())


def test_a_run_past_its_deadline_is_stopped_and_reported(team: TeamFactory) -> None:
    summary = team(ring(4), period_ms=1000, run_timeout_s=0.5, picture=False).run()
    assert summary.status == "timeout" and summary.exit_status == 4
    assert set(summary.statuses().values()) == {"timeout"}
    assert {r["stopped_by"] for r in summary.robots.values()} <= {"SIGINT", "SIGTERM"}
    assert all(r["final_status"] == "terminated" for r in summary.robots.values())


def new_threads(before: set[threading.Thread]) -> list[threading.Thread]:
    return [t for t in threading.enumerate() if t not in before and t.is_alive()]


def test_a_ctrl_c_just_after_the_router_opens_is_held_until_the_run_owns_it(
    team: TeamFactory, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A SIGINT that landed inside the router's zenoh.open once left a session nothing
    closed; its callback threads (not daemons) then kept the orchestrator from exiting."""
    from orchestrator import control
    from orchestrator.runner import TeamRun

    real_open = control.zenoh.open

    def open_then_interrupted(config: object) -> object:
        session = real_open(config)
        os.kill(os.getpid(), signal.SIGINT)  # handled at once, before `open` can keep it
        return session

    before = set(threading.enumerate())
    run = TeamRun(team(ring(3), picture=False).plan())
    monkeypatch.setattr(control.zenoh, "open", open_then_interrupted)
    try:
        with pytest.raises(KeyboardInterrupt):
            run.launch()
        assert run.control is not None and run.control.session is not None
        assert run.sup.children == {}  # the interrupt came before any robot
        # the zygote starts before the router (its imports overlap the open)
        assert run.sup.zygote is not None and run.sup.zygote.alive()
    finally:
        run.finish()
    assert run.control.session is None
    assert not run.sup.zygote.alive()  # the failed launch took its zygote along
    poll_for(lambda: new_threads(before) == [], WAIT_S, what="the router's threads to end")


def test_a_router_that_fails_half_way_through_its_open_is_closed_again(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from orchestrator import control

    def interrupted(run: str, kind: str) -> str:
        raise KeyboardInterrupt

    before = set(threading.enumerate())
    router = control.Control("half", "tcp/127.0.0.1:0")
    monkeypatch.setattr(control.keys, "all_of", interrupted)
    with pytest.raises(KeyboardInterrupt):
        router.open()
    assert router.session is None
    poll_for(lambda: new_threads(before) == [], WAIT_S, what="the router's threads to end")
