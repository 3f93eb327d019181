"""The fork spawner (orchestrator/zygote.py, issue 15): the same estimates as one interpreter
per robot, bit for bit; no orphan when the zygote dies; a 250-robot team (opt-in)."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest
from conftest import WAIT_S

from orchestrator.generate import random_geometric
from orchestrator.procstate import is_alive
from orchestrator.testing import TeamFactory, poll_for


@pytest.mark.slow
def test_forked_robots_give_the_exec_path_estimates_bit_for_bit(team: TeamFactory) -> None:
    topo = random_geometric(10, 0.5, seed=6)
    fork = team(topo, picture=False, spawn="fork", seed=3, agree_rounds=20).run()
    exe = team(topo, picture=False, spawn="exec", seed=3, agree_rounds=20).run()
    assert fork.ok and exe.ok
    for rid in topo.ids:
        f, e = fork.robots[rid], exe.robots[rid]
        assert f["estimate"] == e["estimate"] and f["agreed"] == e["agreed"], rid
    forked_pids = {r["pid"] for r in fork.robots.values()}
    assert len(forked_pids) == 10  # each robot its own process


def test_a_sigkilled_zygote_takes_its_robots_along(team: TeamFactory) -> None:
    topo = random_geometric(6, 0.6, seed=2)
    with team(topo, picture=False).period(10_000).start() as run:
        assert run.wait_ready()
        zygote = run.sup.zygote
        assert zygote is not None
        children = [(c.pid, c.start_ticks) for c in run.sup.children.values()]
        assert all(is_alive(pid, ticks) for pid, ticks in children)
        os.kill(zygote.pid, signal.SIGKILL)
        poll_for(
            lambda: not any(is_alive(pid, ticks) for pid, ticks in children),
            WAIT_S,
            what="the forked robots to die with their zygote",
        )
        summary = run.finish()
    assert all(r["exit_code"] is not None for r in summary.robots.values())


@pytest.mark.scale
def test_a_250_robot_team_completes_with_no_missing_message(team: TeamFactory) -> None:
    """Opt-in (GNNL2_SCALE_TESTS=1; about a minute on 2 cores): issue 15's 250-robot team."""
    topo = random_geometric(250, 0.12, seed=3, max_tries=10_000)
    summary = team(topo, picture=False, ready_timeout_s=300).run()
    assert summary.ok
    assert sum(r["missing"] for r in summary.robots.values()) == 0
    assert summary["options"]["lease_ms"] == 10_000
    assert Path(summary["run_dir"]).exists()


@pytest.mark.scale
def test_a_500_robot_team_completes_past_the_old_shared_memory_limit(team: TeamFactory) -> None:
    """Opt-in (GNNL2_SCALE_TESTS=1; about 75 s on 2 cores): with zenoh's shared-memory
    transport on, the router refused every robot past about 350 (docs/scale.md)."""
    topo = random_geometric(500, 0.071, seed=3, max_tries=10_000)
    summary = team(topo, picture=False, ready_timeout_s=400).run()
    assert summary.ok, summary["status"]
    assert sum(r["missing"] for r in summary.robots.values()) == 0
    assert summary["options"]["progress_every"] == 10
