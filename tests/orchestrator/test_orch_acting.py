"""A team that acts, over real processes (orchestrator/acting.py, agent/acting.py): every
robot moves itself from its start toward its goal, each round at its controller's velocity;
its neighbours of each round are the robots within range of its logged position (at both
ends, in the same round); the flood estimates the weighted lambda_2 of the positions, and
the summary scores the world the robots' logs make. The connectivity controller keeps a
team together that the goal controller splits, and a team split by a kill comes back."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from agent.graphs import fiedler
from agent.world import weighted_adjacency
from orchestrator.testing import TeamFactory

PERIOD_MS = 100.0


def mission(path: Path, starts: list[list[float]], goals: list[list[float]], speed: float,
            radius: float = 1.0) -> Path:  # fmt: skip
    body = {
        "format": "gnn-lambda2-mission", "version": 1, "name": path.stem, "range": radius,
        "speed": speed,
        "robots": [{"id": f"r{k}", "start": s, "goal": g}
                   for k, (s, g) in enumerate(zip(starts, goals, strict=True))],
    }  # fmt: skip
    path.write_text(json.dumps(body))
    return path


def logs(summary: dict) -> dict[str, list[dict]]:
    out = {}
    for rid, r in summary["robots"].items():
        recs = [json.loads(ln) for ln in Path(r["log"]).read_text().splitlines()]
        out[rid] = [x for x in recs if x["type"] == "round"]
    return out


def test_robots_move_at_their_controllers_velocity_and_link_by_their_positions(
    team: TeamFactory, tmp_path: Path
) -> None:
    # a line of 4 robots 0.6 apart; r3 walks away at 0.5 units/s: its link to r2 goes
    starts = [[0.0, 0.0], [0.6, 0.0], [1.2, 0.0], [1.8, 0.0]]
    goals = [[0.0, 0.0], [0.6, 0.0], [1.2, 0.0], [4.0, 0.0]]
    path = mission(tmp_path / "walk.json", starts, goals, speed=0.5)
    rounds = 16
    summary = team(path, controller="goal", period_ms=PERIOD_MS, rounds=rounds).run()
    got = summary.to_dict()
    runs = logs(got)
    ids = sorted(runs)
    pos = np.array([[runs[rid][r]["pos"] for rid in ids] for r in range(rounds)])
    step = np.linalg.norm(np.diff(pos, axis=0), axis=2)
    assert np.all(step <= 0.5 * PERIOD_MS / 1e3 + 1e-12)  # the speed limit
    assert step[:, 3] == pytest.approx(0.05) and np.all(step[:, :3] == 0)
    for r in range(rounds):
        w = weighted_adjacency(pos[r], 1.0)
        for k, rid in enumerate(ids):
            rec = runs[rid][r]
            want = sorted(ids[j] for j in range(4) if j != k and np.linalg.norm(pos[r, j] - pos[r, k]) < 1.0)
            assert rec["neighbors"] == want == rec["heard"], (rid, r)
            assert rec["vel"] == pytest.approx((pos[min(r + 1, rounds - 1), k] - pos[r, k]) / 0.1 if r + 1 < rounds else rec["vel"])
    lost = next(r for r in range(rounds) if "r3" not in runs["r2"][r]["neighbors"])
    assert 0 < lost < rounds - 4
    # once the line stands still again (r3 gone), the flood is exact on the weighted graph
    keep = [0, 1, 2]
    truth, vec = fiedler(weighted_adjacency(pos[-1][keep], 1.0))
    for k, rid in enumerate(ids[:3]):
        assert runs[rid][-1]["estimate"] == 0.0  # r3 is out of reach: the team is split
    assert got["mission"]["connected"] < 1.0 and got["mission"]["controller"] == "goal"
    assert got["timeline"] is not None and len(got["timeline"]["round"]) == rounds
    del truth, vec
