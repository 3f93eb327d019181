"""A robot started by hand: a robot config file, a zenoh config file, and client mode."""

from __future__ import annotations

import json
import os
import signal
from pathlib import Path

from agent_harness import AgentHarness, Router, endpoint, free_ports, poll_for, torch_estimates

PAIR = [(0, 1)]


def test_robot_config_file_and_zenoh_config_file(team: AgentHarness, make_weights) -> None:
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


def test_client_mode_through_a_router(team: AgentHarness, router: Router, make_weights) -> None:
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
    waiting for a neighbour that never comes, SIGTERMs itself (status terminated) instead of
    waiting out its ready timeout, an hour: ending within the poll's deadline is the proof
    (no timing assertion: the help promises a check every 0.25 s, not a deadline)."""
    import subprocess
    import sys

    log = tmp_path / "a.jsonl"
    script = (
        "import os, subprocess, sys\n"
        "p = subprocess.Popen([sys.executable, '-m', 'agent', '--id', 'a', '--neighbors', 'b',"
        f" '--weights', {str(make_weights(2))!r}, '--run-id', 'orphan', '--log', {str(log)!r},"
        " '--ready-timeout-s', '3600', '-l', 'tcp/127.0.0.1:0',"
        " '--parent-pid', str(os.getpid())], stdout=subprocess.DEVNULL,"
        " stderr=subprocess.DEVNULL)\n"
        "print(p.pid, flush=True)\n"
    )
    # the agent holds no pipe of the parent's: run returns as the parent exits
    parent = subprocess.run(
        [sys.executable, "-c", script], capture_output=True, text=True, timeout=60
    )
    pid = int(parent.stdout.split()[0])

    def ended() -> bool:  # gone, or a zombie nobody has reaped yet
        try:
            return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] == "Z"
        except OSError:
            return True

    try:
        poll_for(ended, timeout=120.0, what="the orphaned agent to end (its ready timeout is 1 h)")
        final = [json.loads(x) for x in log.read_text().splitlines()][-1]
        assert final["type"] == "final" and final["status"] == "terminated", final
    finally:
        try:
            os.kill(pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


def test_no_process_of_a_run_uses_zenohs_shared_memory_transport(tmp_path: Path) -> None:
    """Its handshake counters ran out at the router after about 350 robots, which then
    refused every later robot (docs/scale.md): our robots and router turn it off, also over
    a user's zenoh config file (-c) that turns it on."""
    from agent.config import AgentConfig
    from agent.transport import zenoh_config
    from orchestrator.control import router_config

    zconf = tmp_path / "shm.json5"
    zconf.write_text("{ transport: { shared_memory: { enabled: true } } }\n")
    robot = zenoh_config(AgentConfig(id="a", neighbors=("b",), weights="w", run_id="r"))
    from_file = zenoh_config(
        AgentConfig(id="a", neighbors=("b",), weights="w", run_id="r", config=str(zconf))
    )
    router = router_config("tcp/127.0.0.1:7447")
    for conf in (robot, from_file, router):
        assert conf.get_json("transport/shared_memory/enabled") == "false"
