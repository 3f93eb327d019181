"""A team that acts, over real processes (orchestrator/acting.py, agent/acting.py): every
robot moves itself from its start toward its goal at its controller's velocity; its
neighbours of each round are the robots within range of the positions logged (at both ends,
in the same round); the flood estimates the weighted lambda_2 of the positions; the summary
scores the world the logs make. The connectivity controller keeps together a team that the
goal controller splits, and the survivors of a killed cut vertex find each other again."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.graphs import fiedler, lambda2
from agent.world import weighted_adjacency
from orchestrator.options import AUTO
from orchestrator.results.report import format_report
from orchestrator.testing import TeamFactory

PERIOD_MS, DT = 100.0, 0.1


def mission(path: Path, starts: list, goals: list, speed: float) -> Path:
    pairs = enumerate(zip(starts, goals, strict=True))
    robots = [{"id": f"r{k}", "start": s, "goal": g} for k, (s, g) in pairs]
    body = {"format": "gnn-lambda2-mission", "version": 1, "name": path.stem, "range": 1.0,
            "speed": speed, "robots": robots}  # fmt: skip
    path.write_text(json.dumps(body))
    return path


def walk(tmp_path: Path) -> Path:
    """A line of 4 robots 0.6 apart (range 1); r3's goal is far off to the right."""
    starts = [[0.0, 0.0], [0.6, 0.0], [1.2, 0.0], [1.82, 0.0]]
    return mission(tmp_path / "walk.json", starts, [*starts[:3], [4.0, 0.0]], speed=0.5)


def round_logs(summary: dict) -> dict[str, list[dict]]:
    out = {}
    for rid, r in summary["robots"].items():
        recs = [json.loads(ln) for ln in Path(r["log"]).read_text().splitlines()]
        out[rid] = [x for x in recs if x["type"] == "round"]
    return out


def positions(logs: dict[str, list[dict]]) -> np.ndarray:
    ids = sorted(logs)
    return np.array([[logs[i][r]["pos"] for i in ids] for r in range(len(logs[ids[0]]))])


@pytest.mark.slow
def test_robots_move_at_their_velocity_and_link_by_their_positions(
    team: TeamFactory, tmp_path: Path
) -> None:
    rounds = 16
    s = team(
        walk(tmp_path),
        estimator="flood",
        weights=AUTO,
        controller="goal",
        lockstep=True,  # every robot in reach heard each round, whatever the load
        period_ms=PERIOD_MS,
        rounds=rounds,
    ).run()
    got = s.to_dict()
    logs = round_logs(got)
    ids, pos = sorted(logs), positions(logs)
    assert pos.shape == (rounds, 4, 2)
    step = np.linalg.norm(np.diff(pos, axis=0), axis=2)
    assert step[:, 3] == pytest.approx(0.5 * DT) and np.all(step[:, :3] == 0)  # the limit
    for r in range(rounds):
        for k, rid in enumerate(ids):
            rec = logs[rid][r]
            near = [ids[j] for j in range(4) if j != k and np.hypot(*(pos[r, j] - pos[r, k])) < 1]
            assert rec["neighbors"] == near, (rid, r)  # at both ends, in the same round
            assert sorted(rec["heard"] + rec["late"]) == near, (rid, r)  # late: a loaded host
            if r + 1 < rounds:
                assert rec["vel"] == pytest.approx((pos[r + 1, k] - pos[r, k]) / DT)
    lost = [r for r in range(rounds) if "r3" not in logs["r2"][r]["neighbors"]]
    assert lost == list(range(8, rounds))  # |r3 - r2| = 0.62 + 0.05 r reaches the range at r = 8
    for rid in ids[:3]:  # r3 is out of reach: the team is split, its lambda_2 is 0
        assert logs[rid][-1]["estimate"] == 0.0 and logs[rid][-1]["mode"] == "goal"
    mi = s.mission
    assert mi is not None and mi.controller == "goal" and mi.connected == 0.5
    assert mi.longest_disconnected == 8 and mi.min_lambda2 == 0.0 and mi.reached == 0.75
    assert s.timeline is not None and s.timeline.connected == (True,) * 8 + (False,) * 8
    assert "controller goal: connected 50 % of the rounds" in format_report(s)


def test_the_flood_is_exact_on_the_weighted_graph_of_a_team_standing_still(
    team: TeamFactory, tmp_path: Path
) -> None:
    starts = [[0.0, 0.0], [0.7, 0.0], [0.35, 0.5], [1.3, 0.3]]
    path = mission(tmp_path / "still.json", starts, starts, speed=0.5)
    # lockstep: the run is asserted `ok`, no state missed, whatever the machine's load
    s = team(
        path, estimator="flood", weights=AUTO, controller="goal", period_ms=PERIOD_MS, rounds=8,
        lockstep=True,
    ).run()  # fmt: skip
    truth, vec = fiedler(weighted_adjacency(np.array(starts), 1.0))
    assert truth != pytest.approx(lambda2(weighted_adjacency(np.array(starts), 1.0) > 0))
    logs = round_logs(s.to_dict())
    for k, rid in enumerate(sorted(logs)):
        last = logs[rid][-1]
        assert last["estimate"] == pytest.approx(truth, abs=1e-12)
        assert last["fiedler"] == pytest.approx(vec[k], abs=1e-12)  # one vector, one sign
    assert s.true_lambda2 == pytest.approx(truth, abs=1e-12) and s.status == "ok"


def test_the_connectivity_controller_keeps_the_team_the_goal_controller_splits(
    team: TeamFactory, tmp_path: Path
) -> None:
    rounds = 30
    s = team(
        walk(tmp_path),
        estimator="flood",
        weights=AUTO,
        controller="connectivity",
        lockstep=True,  # the same run whatever the machine's load
        period_ms=PERIOD_MS,
        rounds=rounds,
    ).run()
    mi, logs = s.mission, round_logs(s.to_dict())
    assert mi is not None and mi.connected == 1.0 and mi.min_lambda2 > 0
    assert mi.modes.get("connect", 0) > 0
    pos = positions(logs)
    assert pos[-1, 3, 0] - pos[0, 3, 0] > 0.01  # r3 went toward its goal, and stopped short
    assert all("r3" in logs["r2"][r]["neighbors"] for r in range(rounds))


def test_the_survivors_of_a_killed_cut_vertex_reconnect(team: TeamFactory, tmp_path: Path) -> None:
    # r0 - r1 - r2, 0.8 apart: r1 is the cut vertex; killed, it leaves r0 and r2 1.6 apart
    starts = [[0.0, 0.0], [0.8, 0.0], [1.6, 0.0]]
    path = mission(tmp_path / "cut.json", starts, starts, speed=0.5)
    rounds = 30
    opts = {
        "controller": "connectivity",
        "period_ms": PERIOD_MS,
        "rounds": rounds,
        "lockstep": True,
    }
    s = team(path, estimator="flood", weights=AUTO, **opts).kill("r1", at_round=5).run()
    logs = round_logs(s.to_dict())
    assert s.robot("r1")["status"] == "killed"
    modes = [rec["mode"] for rec in logs["r0"]]
    assert "reconnect" in modes
    back = next(r for r, rec in enumerate(logs["r0"]) if r > 5 and "r2" in rec["neighbors"])
    assert back < rounds - 5
    for rid in ("r0", "r2"):  # together again, and they stay so
        assert all(("r2" if rid == "r0" else "r0") in rec["neighbors"] for rec in logs[rid][back:])
    gap = np.linalg.norm(np.array(logs["r0"][-1]["pos"]) - np.array(logs["r2"][-1]["pos"]))
    assert gap < 1.0
    assert s.mission is not None and s.mission.longest_disconnected >= 1
    assert s.timeline is not None and s.timeline.connected[-1]


def test_a_mission_needs_a_controller_and_a_team_that_acts_refuses_a_learned_model(
    team: TeamFactory, tmp_path: Path
) -> None:
    path = walk(tmp_path)
    with pytest.raises(ValueError, match="give --controller"):
        team(path, estimator="flood", weights=AUTO, period_ms=PERIOD_MS, rounds=4).plan()
    with pytest.raises(ValueError, match="needs --period-ms"):
        team(path, estimator="flood", weights=AUTO, controller="goal", rounds=4).plan()
    with pytest.raises(ValueError, match="drop --weights"):
        team(path, controller="goal", period_ms=PERIOD_MS, rounds=4).plan()  # test weights
    plan = team(path, controller="goal", period_ms=PERIOD_MS, duration_s=1.0,
                weights=AUTO).plan()  # fmt: skip
    assert plan.estimator == "flood" and plan.steps == 10
    assert all(len(c.neighbors) == 3 and c.controller == "goal" for c in plan.agents.values())


def test_the_learned_controller_runs_on_real_robots_and_keeps_the_walk_together(
    team: TeamFactory, tmp_path: Path
) -> None:
    """--controller learned (agent/policy.py, the shipped policy): the same walk as above,
    which the goal controller splits at round 8, stays connected, within the speed limit."""
    rounds = 20
    opts = {"controller": "learned", "period_ms": PERIOD_MS, "rounds": rounds, "lockstep": True}
    s = team(walk(tmp_path), estimator="flood", weights=AUTO, **opts).run()
    logs = round_logs(s.to_dict())
    step = np.linalg.norm(np.diff(positions(logs), axis=0), axis=2)
    assert np.all(step <= 0.5 * DT + 1e-12)
    assert s.mission is not None and s.mission.controller == "learned"
    assert s.mission.connected == 1.0 and s.mission.min_lambda2 > 0
    assert float(step[:, 3].sum()) > 0.0  # r3 moved toward its goal
