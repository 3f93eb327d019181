"""The batch form of a moving team (agent/simulate.py `Heard.moving`, `flood_moving`,
`gnn_moving`, `classical_run`: what ``python -m trainer sweep --axis speed`` runs) against
real processes: a 6-robot random waypoint team over Zenoh gives every robot the same
estimate in every round, to 1e-9 for the flood and to float tolerance for the learned models
(the test weights and a hop-profile model, general-T4, each in windows of its T) and the
classical estimator."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from conftest import REPO

from agent.classical import PowerIteration, start_value
from agent.inputs import random_inputs
from agent.model import NumpyGNN
from agent.simulate import Heard, classical_run, flood_moving, gnn_moving
from agent.weights import load_weights
from agent.world import Timeline
from orchestrator.generate import random_geometric
from orchestrator.options import AUTO
from orchestrator.testing import TeamFactory

#: 400 ms rounds leave room for a loaded machine (at 200 ms, 6 robots on 2 busy cores missed
#: states); speed 0.125 moves a robot 0.05 a round
ROUNDS, PERIOD_MS = 16, 400.0
MOTION = {"motion": "waypoint", "speed": 0.125, "pause_s": 0.0, "arena": (0.0, 0.0, 1.0, 1.0)}


def heard_of(tl: Timeline) -> Heard:
    index = {r: k for k, r in enumerate(tl.ids)}
    per = []
    for links in tl.links:
        a = np.zeros((len(tl.ids), len(tl.ids)))
        for u, v in links:
            a[index[u], index[v]] = a[index[v], index[u]] = 1.0
        per.append(a)
    return Heard.moving(tl.ids, per, seed=0)


def logged(summary_dict: dict, ids: tuple[str, ...]) -> np.ndarray:
    """[rounds, n] every robot's round-record estimate (NaN where it logged none)."""
    out = np.full((ROUNDS, len(ids)), np.nan)
    for k, rid in enumerate(ids):
        for line in Path(summary_dict["robots"][rid]["log"]).read_text().splitlines():
            rec = json.loads(line)
            if rec["type"] == "round" and rec.get("estimate") is not None:
                out[rec["round"], k] = rec["estimate"]
    return out


@pytest.fixture
def moving_team(tmp_path: Path) -> Path:
    return random_geometric(6, 0.45, seed=3).write(tmp_path / "team6.json")


@pytest.mark.slow
def test_the_batch_form_of_a_moving_team_is_what_real_robots_estimate(
    team: TeamFactory, moving_team: Path, weights4: Path
) -> None:
    runs = {
        "flood": {"estimator": "flood", "weights": AUTO, "rounds": ROUNDS},
        "classical": {"estimator": "classical", "weights": AUTO, "rounds": ROUNDS},
        "gnn-test": {"rounds": ROUNDS},  # the test weights, T = 4
        "general-T4": {"rounds": ROUNDS, "weights": REPO / "weights" / "general-T4.l2w"},
    }
    tl: Timeline | None = None
    for name, options in runs.items():
        # on the clock: in lockstep the flood's last round once differed (docs/next-steps.md)
        moving = team(moving_team, period_ms=PERIOD_MS, **options).move(**MOTION)
        plan = moving.plan()
        assert plan.timeline is not None
        if tl is None:
            tl = plan.timeline
            assert tl.changes >= 4 and len(set(tl.links)) >= 3  # the team really moves
        assert plan.timeline.links == tl.links
        summary = moving.run(picture=False)
        assert summary.status == "ok", (name, summary.to_dict())
        real = logged(summary.to_dict(), tl.ids)
        heard = heard_of(tl)
        # every robot logs an estimate in every round (the classical one from round 2)
        assert np.isfinite(real).sum() >= (ROUNDS - 2) * len(tl.ids), name
        if name == "flood":
            batch = flood_moving(heard, ROUNDS)
            assert (batch[tl.lambda2 == 0.0] == 0.0).any()  # a split round's 0, once known
            np.testing.assert_allclose(real, batch, rtol=0, atol=1e-9, err_msg=name)
            continue
        if name == "classical":
            algo = PowerIteration(ROUNDS, len(tl.ids))
            _, batch = classical_run(algo, heard, [start_value(0, r) for r in tl.ids], True)
        else:
            weights = load_weights(weights4 if name == "gnn-test" else runs[name]["weights"])
            k = weights.config.random_inputs
            rand = random_inputs(0, tl.ids, k) if k else None
            batch = gnn_moving(NumpyGNN(weights), heard, ROUNDS, rand, size=len(tl.ids))
        np.testing.assert_allclose(real, batch, rtol=1e-9, atol=1e-9, err_msg=name)
