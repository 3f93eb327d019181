"""A robot started by hand: a robot config file, a zenoh config file, and client mode."""

from __future__ import annotations

import json

import pytest
from agent_harness import Router, Team, endpoint, free_ports, torch_estimates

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
