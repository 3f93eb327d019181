"""A robot that acts: its options (agent/config.py `_check_acting`) and its body's pure parts
(agent/acting.py `Body`, `mode_of`), without processes."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from agent.acting import Body, mode_of
from agent.config import AgentConfig, ConfigError, parse_args
from agent.control import Controller

BASE = AgentConfig(
    id="a", run_id="run1", estimator="flood", neighbors=("b", "c"), controller="goal",
    start=(0.0, 0.0), goal=(-1.0, 2.0), range=1.0, speed_max=0.5, period_ms=100.0, rounds=10,
)  # fmt: skip


def test_a_robot_that_acts_round_trips_through_its_command_line() -> None:
    cfg = BASE.validate()
    argv = cfg.to_argv()
    assert "--goal=-1.0,2.0" in argv  # a value starting with '-' is not read as a flag
    assert parse_args(argv) == cfg and cfg.acts


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"start": None}, "--controller needs --start"),
        ({"speed_max": 0.0}, "--speed-max must be a finite number > 0"),
        ({"goal": (1.0, 2.0, 3.0)}, "as many coordinates"),
        ({"start": (0.0,), "goal": (1.0,)}, "2 or 3 finite numbers"),
        ({"estimator": "gnn", "weights": "w.l2w"}, "needs a Fiedler vector"),
        ({"period_ms": 0.0}, "--period-ms P > 0"),
        ({"rounds": None}, "--rounds N"),
        ({"links": "links.json"}, "two kinds of moving team"),
        ({"controller": None}, "--start is for a robot that acts"),
        ({"policy": "p.l2w"}, "--policy FILE is for --controller learned"),
        ({"controller": "learned"}, "--policy FILE is for --controller learned"),
    ],
)
def test_a_robot_that_acts_refuses_what_it_cannot_run(change: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        replace(BASE, **change).validate()


def test_the_body_links_by_position_and_moves_at_most_its_speed() -> None:
    body = Body(BASE.validate())
    body.hear(0, {"b": ((0.5, 0.0), 0.3), "c": ((1.5, 0.0), None)})
    assert body.in_range({"b", "c"}) == {"b"}
    assert body.in_range({"c"}) == frozenset()  # b is dead: not a neighbour
    w = body.weights(frozenset({"b"}))
    assert w == {"b": 1.0}  # 0.5 = half the range: the weight has not begun to fall
    body.act(0.5, None, frozenset({"b"}), None)
    assert np.linalg.norm(body.p) == pytest.approx(0.5 * 0.1)  # saturated: speed x period
    assert body.u @ np.array([-1.0, 2.0]) > 0  # toward the goal


def test_the_reach_holds_every_robot_that_can_have_come_in_range() -> None:
    # range 1, speed 0.5, period 0.1 s: a robot moves at most 0.05 a round
    body = Body(replace(BASE, neighbors=("b", "c", "d", "e")).validate())
    body.hear(0, {"b": ((0.5, 0.0), None), "c": ((1.2, 0.0), None), "e": ((1.04, 0.0), None)})
    live = {"b", "c", "d", "e"}
    # round 0: b in range, d never heard (in reach), e within one round's move, c not
    assert body.reach(1, live) == {"b", "d", "e"}
    assert body.reach(1, live - {"d"}) == {"b", "e"}  # d is dead: not waited for
    # unheard since round 0, c (0.2 beyond the range) may be in range from round 4 on
    assert body.reach(3, live) == {"b", "d", "e"}
    assert body.reach(4, live) == {"b", "c", "d", "e"}
    body.hear(4, {"c": ((1.3, 0.0), None)})  # heard again: farther, out of reach again
    assert body.reach(5, live) == {"b", "d", "e"}
    body.p = np.array([0.5, 0.0])  # when I come near, it is in reach again
    assert "c" in body.reach(5, live)


def test_the_body_keeps_to_its_speed_limit_whatever_the_controller_says() -> None:
    body = Body(BASE.validate())
    body.controller.velocity = lambda sense: np.array([30.0, 40.0])  # 100 x the limit
    body.act(1.0, None, frozenset(), None)
    assert np.linalg.norm(body.u) == pytest.approx(0.5)
    assert body.p == pytest.approx([0.03, 0.04])


def test_the_mode_says_what_the_controller_does() -> None:
    conn = Controller("connectivity", 1.0, 0.5)
    assert mode_of(Controller("goal", 1.0, 0.5), 0.0, None) == "goal"
    assert mode_of(conn, None, None) == "wait"
    assert mode_of(conn, 0.0, None) == "wait" and mode_of(conn, 0.0, np.zeros(2)) == "reconnect"
    assert mode_of(conn, conn.params.threshold / 2, None) == "connect"
    assert mode_of(conn, conn.params.threshold * 2, None) == "goal"
