"""A robot started by hand: a robot config file, a zenoh config file, and client mode."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

import pytest
from agent_harness import Router, Team, endpoint, free_ports, poll_for, torch_estimates

pytestmark = pytest.mark.slow
PAIR = [(0, 1)]


def test_robot_config_file_and_zenoh_config_file(team: Team, make_weights) -> None:
    weights = make_weights(4, seed=21)
    p0, p1 = free_ports(2)
    zconf = team.root / "zenoh.json5"
    zconf.write_text(
        "// zenoh's own format, as its examples take it with -c\n"
        f'{{ listen: {{ endpoints: ["{endpoint(p0)}"] }}, transport: {{ link: {{ tx: {{ lease: 2000 }} }} }} }}\n'  # noqa: E501
    )
    robot = team.root / "r0.json"
    robot.write_text(
        json.dumps(
            {
                "neighbors": ["r1"],
                "weights": str(weights),
                "config": str(zconf),
                "autostart": True,
                "ready_timeout_s": 120,
                "round_timeout_ms": 60000,
            }
        )
    )
    team.spawn("r0", ["--robot-config", str(robot)])  # --id, --run-id and --log are flags
    args = ["--neighbors", "r0", "--weights", str(weights), "-l", endpoint(p1), "-e", endpoint(p0)]
    team.spawn("r1", [*args, "--autostart", "--ready-timeout-s", "120"])
    assert team.wait_all() == {"r0": 0, "r1": 0}
    expected = torch_estimates(weights, 2, PAIR)
    for i in range(2):
        assert abs(team.robots[f"r{i}"].final()["estimate"] - expected[i]) <= 1e-5


def test_client_mode_through_a_router(team: Team, router: Router, make_weights) -> None:
    weights = make_weights(2, seed=22)
    for rid, other in (("r0", "r1"), ("r1", "r0")):
        args = ["--neighbors", other, "--weights", str(weights), "--mode", "client"]
        team.spawn(rid, [*args, "-e", router.endpoint, "--autostart", "--ready-timeout-s", "120"])
    assert team.wait_all() == {"r0": 0, "r1": 0}
    expected = torch_estimates(weights, 2, PAIR)
    for i in range(2):
        assert abs(team.robots[f"r{i}"].final()["estimate"] - expected[i]) <= 1e-5


def test_an_agent_whose_parent_dies_exits_on_its_own(tmp_path: Path, make_weights) -> None:
    """--parent-pid: the orchestrator died (here: a parent that exits at once); the robot,
    waiting for a neighbour that never comes, ends within about a second, status
    terminated, instead of waiting out its ready timeout."""
    import subprocess
    import sys
    import time

    log = tmp_path / "a.jsonl"
    script = (
        "import os, subprocess, sys\n"
        "p = subprocess.Popen([sys.executable, '-m', 'agent', '--id', 'a', '--neighbors', 'b',"
        f" '--weights', {str(make_weights(2))!r}, '--run-id', 'orphan', '--log', {str(log)!r},"
        " '--ready-timeout-s', '60', '-l', 'tcp/127.0.0.1:0', '--parent-pid', str(os.getpid())])\n"
        "print(p.pid, flush=True)\n"
    )
    parent = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    pid = int(parent.stdout.split()[0])

    def ended() -> bool:  # gone, or a zombie nobody has reaped yet
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
        except OSError:
            return True

    t0 = time.monotonic()
    try:
        poll_for(ended, 30.0, what="the orphaned agent to end")
        gone = time.monotonic() - t0
        final = [json.loads(x) for x in log.read_text().splitlines()][-1]
        assert final["type"] == "final" and final["status"] == "terminated", final
        assert gone < 15.0  # about 1 s here; generous for a loaded machine (ready timeout: 60)
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_no_process_of_a_run_uses_zenohs_shared_memory_transport() -> None:
    """Its handshake counters ran out at the router after about 350 robots, which then
    refused every later robot (docs/scale.md); zenoh's default is on."""
    import zenoh

    from agent.config import AgentConfig
    from agent.transport import zenoh_config
    from orchestrator.control import router_config

    assert zenoh.Config().get_json("transport/shared_memory/enabled") == "true"
    robot = zenoh_config(AgentConfig(id="a", neighbors=("b",), weights="w", run_id="r"))
    router = router_config("tcp/127.0.0.1:7447")
    for conf in (robot, router):
        assert conf.get_json("transport/shared_memory/enabled") == "false"
