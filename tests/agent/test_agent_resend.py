"""A neighbour that comes back (its ``alive`` token returns: a link was down past the lease)
gets my last two states again: what I put while it was cut off is lost, and it may be
waiting for it (docs/protocol.md, "What a missing neighbour contributes")."""

from __future__ import annotations

import json
from pathlib import Path

from agent import keys, link, runtime
from agent.config import parse_args
from agent.log import JsonLog


class Publisher:
    """A zenoh publisher stand-in: what was put, in order."""

    def __init__(self) -> None:
        self.puts: list[bytes] = []

    def put(self, payload: bytes) -> None:
        self.puts.append(payload)


def test_a_revived_neighbour_gets_my_last_two_states_again(tmp_path: Path) -> None:
    argv = ["--id", "1", "--neighbors", "0,2", "--estimator", "classical", "--run-id", "t"]
    cfg = parse_args([*argv, "--log", str(tmp_path / "1.jsonl")])
    robot = runtime.Robot(cfg, None, JsonLog(cfg.log), None)
    pub = Publisher()
    robot.link._state_pub = pub  # type: ignore[assignment]
    for n in ("0", "2"):
        robot._handle((link.LIVE, keys.alive("t", n), True))
    robot.tokens.go()
    for t, payload in enumerate((b"s0", b"s1", b"s2")):
        robot._send(t, payload)
    robot._handle((link.LIVE, keys.alive("t", "0"), False))  # its link is down: dead
    robot._handle((link.LIVE, keys.alive("t", "2"), True))  # a token seen again: not revived
    assert pub.puts == [b"s0", b"s1", b"s2"]
    robot._handle((link.LIVE, keys.alive("t", "0"), True))  # back
    assert pub.puts == [b"s0", b"s1", b"s2", b"s1", b"s2"]
    robot.log.close()
    records = [json.loads(line) for line in (tmp_path / "1.jsonl").read_text().splitlines()]
    revived = [r for r in records if r["type"] == "revived"]
    assert len(revived) == 1 and revived[0]["robot"] == "0" and revived[0]["resent"] == 2
    assert robot.traffic.bytes_out == 5 * 2  # the states put again crossed the wire too
