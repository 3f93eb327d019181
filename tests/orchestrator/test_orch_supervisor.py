"""The supervisor on small misbehaving children: escalation, frozen children, no leftovers."""

from __future__ import annotations

import signal
from pathlib import Path

import pytest
from conftest import WAIT_S, child_command

from orchestrator.procstate import ProcState, is_alive, is_frozen
from orchestrator.supervisor import Supervisor
from orchestrator.testing import poll_for


@pytest.fixture
def sup() -> Supervisor:
    s = Supervisor()
    yield s
    s.kill_all_now()
    assert not s.leftover()


def spawn(sup: Supervisor, tmp_path: Path, name: str, *flags: str):
    marker = tmp_path / f"{name}.marker"
    child = sup.spawn(
        name, child_command("misbehave", "--marker", str(marker), *flags), tmp_path / f"{name}.out"
    )
    poll_for(marker.exists, WAIT_S, what=f"{name} to set its signal handlers")
    return child, marker


def test_escalation_picks_the_first_signal_that_works(sup: Supervisor, tmp_path: Path) -> None:
    polite, _ = spawn(sup, tmp_path, "polite")
    term, _ = spawn(sup, tmp_path, "term", "--ignore", "INT")
    stubborn, _ = spawn(sup, tmp_path, "stubborn", "--ignore", "INT,TERM")
    how = sup.stop_all(int_timeout=1.0, term_timeout=1.0)
    assert how == {"polite": "SIGINT", "term": "SIGTERM", "stubborn": "SIGKILL"}
    assert polite.returncode == 0 and term.exit_signal == "SIGTERM"
    assert stubborn.exit_signal == "SIGKILL" and stubborn.state is ProcState.SIGNALLED
    assert sup.leftover() == [] and not any(
        is_alive(c.pid, c.start_ticks) for c in (polite, term, stubborn)
    )


def test_a_frozen_child_is_continued_so_it_can_act_on_sigint(
    sup: Supervisor, tmp_path: Path
) -> None:
    child, _ = spawn(sup, tmp_path, "frozen")
    child.send(signal.SIGSTOP)
    poll_for(lambda: is_frozen(child.pid), WAIT_S, what="the child to freeze")
    assert child.state is ProcState.FROZEN
    assert sup.stop_all(int_timeout=WAIT_S) == {"frozen": "SIGINT"}
    assert child.returncode == 0


def test_exit_code_and_rss(sup: Supervisor, tmp_path: Path) -> None:
    crash, _ = spawn(sup, tmp_path, "crash", "--exit-code", "7")
    sleeper, _ = spawn(sup, tmp_path, "sleeper")
    assert sup.wait_all(WAIT_S, [crash]) and crash.returncode == 7
    assert crash.state is ProcState.EXITED and crash.rss() is None
    assert (sleeper.rss() or 0) > 1 << 20
    assert not sup.wait_all(0.05, [sleeper])  # bounded wait, still running
    assert sup.stop_all() == {"sleeper": "SIGINT"}


def test_leftover_ignores_a_reused_pid(sup: Supervisor, tmp_path: Path) -> None:
    child, _ = spawn(sup, tmp_path, "sleeper")
    assert sup.leftover() == [child.pid]
    assert not is_alive(child.pid, (child.start_ticks or 0) + 1)  # same pid, other process
    sup.stop_all()
    assert sup.leftover() == []


def test_spawn_twice_is_an_error(sup: Supervisor, tmp_path: Path) -> None:
    spawn(sup, tmp_path, "one")
    with pytest.raises(ValueError, match="already spawned"):
        sup.spawn("one", child_command("misbehave"))
