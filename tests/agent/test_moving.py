"""A moving team's parts without processes: the links file (agent/schedule.py), the inbox's
gate, the access control of a moving robot, and the flood re-converging on a changing graph
when every robot relinks at the round boundary (agent/flood.py `LinkState.relink`)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from agent import schedule, wire
from agent.config import AgentConfig
from agent.flood import LinkState
from agent.graphs import laplacian_lambda2
from agent.security import robot_acl, robot_cn
from agent.transport import zenoh_config

RUN = "mv"
IDS = ("a", "b", "c", "d", "e")
#: a line b-c-d-e; a is linked to b, then c, then d and e, and ends between c and d
ROUNDS: tuple[tuple[tuple[str, str], ...], ...] = (
    (("a", "b"), ("b", "c"), ("c", "d"), ("d", "e")),
    (("a", "b"), ("a", "c"), ("b", "c"), ("c", "d"), ("d", "e")),
    (("a", "d"), ("a", "e"), ("b", "c"), ("c", "d"), ("d", "e")),
    (("a", "c"), ("a", "d"), ("b", "c"), ("c", "d"), ("d", "e")),
)
SPANS = (3, 4, 6, 12)  # rounds spent in each graph


def per_round() -> list[tuple[tuple[str, str], ...]]:
    return [g for g, n in zip(ROUNDS, SPANS, strict=True) for _ in range(n)]


def test_a_links_file_round_trips_and_gives_each_robot_its_own(tmp_path: Path) -> None:
    path = schedule.write(tmp_path / "links.json", IDS, per_round(), 200.0)
    a = schedule.load(path, "a")
    assert a.at(0) == {"b"} and a.at(3) == {"b", "c"} and a.at(7) == {"d", "e"}
    assert a.at(10_000) == {"c", "d"} and a.at(-1) == {"b"}  # clamped to the file's rounds
    assert a.union == {"b", "c", "d", "e"} and a.team == {"b", "c", "d", "e"}
    assert schedule.load(path, "b").union == {"a", "c"} and a.period_ms == 200.0


@pytest.mark.parametrize(
    ("change", "message"),
    [
        ({"format": "other"}, "not a gnn-lambda2-links file"),
        ({"version": 9}, "version 9"),
        ({"extra": 1}, "unknown keys"),
        ({"robots": ["a", "a"]}, "each robot once"),
        ({"rounds": []}, "non-empty"),
        ({"rounds": [[["a", "a"]]]}, "round 0: a link must be two different robots"),
        ({"rounds": [[["a", "z"]]]}, "round 0: a link must be two different robots"),
        ({"rounds": [[["a", "b"], ["b", "a"]]]}, "listed twice"),
    ],
)
def test_a_bad_links_file_is_one_line_naming_it(tmp_path: Path, change: dict, message: str) -> None:
    body = {"format": schedule.FORMAT, "version": 1, "period_ms": 1.0, "robots": list(IDS),
            "rounds": [[["a", "b"]]]}  # fmt: skip
    path = tmp_path / "links.json"
    path.write_text(json.dumps({**body, **change}))
    with pytest.raises(schedule.ScheduleError, match=message) as err:
        schedule.load(path, "a")
    assert str(path) in str(err.value) and "\n" not in str(err.value)


def test_the_gate_drops_a_neighbour_not_linked_in_the_messages_round() -> None:
    inbox = wire.Inbox(run=RUN, neighbors=frozenset({"b", "c"}), hidden_size=2, steps=8)
    inbox.gate = lambda t: frozenset({"b"} if t < 2 else {"c"})
    h = np.zeros(2)
    for sender, t in [("b", 0), ("c", 0), ("b", 2), ("c", 2)]:
        inbox.offer(f"gnnl2/{RUN}/state/{sender}", wire.encode(wire.State(RUN, sender, t, h)))
    assert set(inbox.states(0)) == {"b"} and set(inbox.states(2)) == {"c"}
    assert inbox.dropped["off_link"] == 2


def test_a_moving_robots_access_control_admits_the_whole_team_and_no_one_else() -> None:
    cfg = AgentConfig(id="a", neighbors=("b",), run_id=RUN, tls_ca="ca.pem",
                      tls_cert="a.pem", tls_key="a.key")  # fmt: skip
    team = {"b", "c", "d", "e"}
    acl = json.loads(zenoh_config(cfg, team).get_json("access_control"))
    names = {n for s in acl["subjects"] for n in s["cert_common_names"]}
    assert names == {robot_cn(r) for r in team} | {"orchestrator"}
    assert len(acl["rules"]) == len(robot_acl(RUN, "a", sorted(team))["rules"])
    fleet = next(s for s in acl["subjects"] if s["id"] == "fleet")["cert_common_names"]
    assert sorted(fleet) == sorted([robot_cn(r) for r in team] + ["orchestrator"])
    static = json.loads(zenoh_config(cfg).get_json("access_control"))
    fleet = next(s for s in static["subjects"] if s["id"] == "fleet")["cert_common_names"]
    assert sorted(fleet) == sorted([robot_cn("b"), "orchestrator"])


def lockstep(
    links: list[tuple[tuple[str, str], ...]], killed: dict[str, int] | None = None
) -> dict[str, list[float | None]]:
    """Every robot's flood, relinked to round t's neighbours before its message of round t
    (as agent/moving.py does), each hearing exactly its neighbours of the round; a robot in
    ``killed`` sends nothing from that round on and its neighbours see its token go."""
    killed = killed or {}
    sched = {r: schedule.LinkSchedule.of_links(r, IDS, links) for r in IDS}
    union = {r: sched[r].union for r in IDS}
    robots = {r: LinkState(r, union[r], team=IDS) for r in IDS}
    out: dict[str, list[float | None]] = {r: [] for r in IDS}
    for t in range(len(links)):
        live = [r for r in IDS if killed.get(r, len(links)) > t]
        dead = set(IDS) - set(live)
        for r in live:
            robots[r].relink(t, sched[r].at(t))
        msgs = {r: robots[r].message(RUN, t) for r in live}
        for r in live:
            heard = {s: msgs[s] for s in sched[r].at(t) if s in msgs}
            robots[r].step(t, heard, gone=dead & union[r])
            out[r].append(robots[r].estimate)
    return out


def test_the_flood_is_exact_on_each_graph_within_d_plus_1_rounds_of_its_change() -> None:
    links = per_round()
    estimates = lockstep(links)
    start = 0
    for graph, span in zip(ROUNDS, SPANS, strict=True):
        truth = laplacian_lambda2(IDS, graph)
        settle = start + 4  # D = 3 or 4 on these graphs: D + 1 rounds, change round included
        for r in IDS:
            for t in range(settle, start + span):
                assert estimates[r][t] == pytest.approx(truth, abs=1e-9), (r, t)
        start += span


def _agent(*args: str) -> subprocess.CompletedProcess[str]:
    cmd = [sys.executable, "-m", "agent", "--id", "a", "--run-id", RUN, "--estimator", "flood"]
    return subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=60)


def test_the_agent_refuses_a_links_file_it_cannot_follow(tmp_path: Path) -> None:
    path = schedule.write(tmp_path / "links.json", IDS, [(("a", "b"),), (("a", "c"),)], 1.0)
    done = _agent("--neighbors", "b", "--links", str(path))
    assert done.returncode == 2
    assert "--links: ['c'] are linked to me but not --neighbors" in done.stderr
    (tmp_path / "bad.json").write_text("{}")
    done = _agent("--neighbors", "b,c", "--links", str(tmp_path / "bad.json"))
    assert done.returncode == 2 and "links file" in done.stderr and "bad.json" in done.stderr


def test_a_learned_model_runs_whole_windows() -> None:
    schedule.check_windows(8, SimpleNamespace(steps=4, uses_hops=True))
    with pytest.raises(ValueError, match="--rounds 6 must be a multiple of the model's T = 4"):
        schedule.check_windows(6, SimpleNamespace(steps=4, uses_hops=False))


def test_a_moving_flood_estimates_0_while_the_team_is_split_and_exact_once_rejoined() -> None:
    line = (("b", "c"), ("c", "d"), ("d", "e"))
    links = [ROUNDS[0]] * 6 + [line] * 8 + [ROUNDS[1]] * 8  # a drifts away, then comes back
    estimates = lockstep(links)
    for r in IDS:
        assert estimates[r][5] == pytest.approx(laplacian_lambda2(IDS, ROUNDS[0]), abs=1e-9)
        for t in range(6 + 5, 14):  # D + 1 = 4 rounds on the line (its own round included)
            assert estimates[r][t] == 0.0, (r, t)
        for t in range(14 + 5, 22):
            assert estimates[r][t] == pytest.approx(laplacian_lambda2(IDS, ROUNDS[1]), abs=1e-9)


def test_a_killed_robot_is_buried_so_the_survivors_estimate_their_own_team() -> None:
    links = [ROUNDS[0]] * 16  # the line a-b-c-d-e; e dies at round 6
    estimates = lockstep(links, killed={"e": 6})
    survivors = ("a", "b", "c", "d")
    truth = laplacian_lambda2(survivors, ROUNDS[0][:3])
    for r in survivors:
        for t in range(6 + 5, 16):
            assert estimates[r][t] == pytest.approx(truth, abs=1e-9), (r, t)


def test_a_dead_neighbour_gained_later_is_not_linked_and_a_revived_one_is() -> None:
    """Robot e died (its token is gone) before a ever meets it: relinking a to {d, e} must
    not list e in a's record (no survivor would confirm that link, and a's team would not
    close), and e is heard again if its token comes back."""
    a = LinkState("a", {"b", "d", "e"})
    a.relink(0, {"b"})
    assert a.db["a"].neighbors == {"b"}
    a.relink(6, {"d", "e"}, gone={"e"})
    assert a.db["a"].neighbors == {"d"} and a.neighbors == {"d", "e"}
    e = LinkState("e", {"a", "d"})
    e.relink(6, {"a", "d"})
    a.step(6, {"e": e.message(RUN, 6)})
    assert "e" in a.db["a"].neighbors  # heard: linked again (a revived token)


def test_a_moving_robot_neither_waits_for_nor_links_a_neighbour_that_died_before_they_met(
    tmp_path: Path,
) -> None:
    """agent/moving.py `MovingRobot` (no session opened): e's token went before round 6,
    the first round a is linked to it; a's round 6 waits for d alone and its flood record
    lists d alone, while its logged neighbours are the world's, d and e."""
    from agent.log import JsonLog
    from agent.moving import MovingRobot

    path = schedule.write(tmp_path / "links.json", IDS, per_round(), 200.0)
    sched = schedule.load(path, "a")
    cfg = AgentConfig(id="a", neighbors=tuple(sorted(sched.union)), estimator="flood",
                      rounds=len(per_round()), run_id=RUN, links=str(path))  # fmt: skip
    robot = MovingRobot(cfg, None, JsonLog(tmp_path / "a.jsonl"), zenoh_config(cfg), sched)
    robot.alive.update({"b", "c", "d", "e"})
    robot.tokens.go()
    robot.tokens.seen(f"gnnl2/{RUN}/alive/e", False)  # e is killed
    assert "e" in robot.inbox.dead
    robot.model.message(7)  # round 7: a's neighbours are d and e
    assert robot.neighbors == {"d", "e"} and robot.algo.links.db["a"].neighbors == {"d"}
    robot.inbox.advance(7)
    assert robot._heard_all({"d": object()})()
    assert not robot._heard_all({})()
