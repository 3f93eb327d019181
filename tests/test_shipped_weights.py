"""The weights the project ships: every file loads, says what it is, and still estimates well.

Run through the agent's numpy model (what a team runs), on fresh random geometric graphs
drawn with a fixed seed (so the numbers are the same every run), not the validation set the
files were selected on.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent.model import NumpyGNN
from agent.weights import FORMAT_VERSION, PAPER_DEGREES, load_weights, outside_reasons
from orchestrator import envelope
from orchestrator.formats import load_topology
from orchestrator.options import AUTO, DEFAULT_WEIGHTS
from orchestrator.topology import Topology
from trainer.data import GraphSpec, generate
from trainer.sizes import SizeConfig, fresh_sets, gnn_estimator, rel_stats

WEIGHTS = Path(__file__).resolve().parents[1] / "weights"
NAMES = [f"{r}-T{t}" for r in ("local", "global") for t in (2, 4, 8)]


@pytest.fixture(scope="module")
def fresh() -> list[tuple[np.ndarray, float]]:
    gs = generate(GraphSpec(count=300, seed=20261213))
    return [(a, float(lam)) for n in gs.adj for a, lam in zip(gs.adj[n], gs.lam2[n], strict=True)]


def _fresh_mae(name: str, graphs: list[tuple[np.ndarray, float]]) -> float:
    """Mean absolute error of a shipped model, run by the agent's numpy model, over graphs."""
    model = NumpyGNN(load_weights(WEIGHTS / f"{name}.l2w"))
    return float(np.mean([np.abs(model.run_graph(a) - lam).mean() for a, lam in graphs]))


@pytest.mark.parametrize("name", NAMES)
def test_shipped_file_loads_and_matches_its_name(name: str) -> None:
    w = load_weights(WEIGHTS / f"{name}.l2w")
    readout, steps = name.split("-T")
    assert (w.config.readout, w.config.steps, w.config.hidden_size) == (readout, int(steps), 100)
    # version 2: the checksum covers the header; the envelope is the paper setting's
    assert 2 <= w.version <= FORMAT_VERSION == 3  # 3: the files that carry an interval
    assert w.envelope == {"sizes": [9, 11], "families": ["rgg"], **PAPER_DEGREES}
    prov = w.provenance
    assert prov["train_data"]["count"] == 100_000 and prov["train_data"]["family"] == "rgg"
    assert prov["epochs_trained"] == prov["training"]["epochs"] == len(prov["history"])
    # the paper's budget, with the learning rate decayed over all of it (weights/README.md)
    assert prov["epochs_trained"] == 100
    assert prov["training"]["lr"] == 1e-3 and prov["training"]["decay_epochs"] in (-1, 100)


@pytest.mark.parametrize("name", NAMES)
def test_shipped_model_error_on_fresh_graphs_is_near_its_recorded_one(
    name: str, fresh: list[tuple[np.ndarray, float]]
) -> None:
    mae = _fresh_mae(name, fresh)
    recorded = float(load_weights(WEIGHTS / f"{name}.l2w").provenance["val_mae"])
    # 300 fresh graphs against the 10,000 of validation: same distribution, so close
    assert abs(mae - recorded) <= 0.25 * recorded + 0.005, (mae, recorded)
    assert mae < 0.3  # a constant predictor scores about 0.36


def test_default_model_meets_the_target(fresh: list[tuple[np.ndarray, float]]) -> None:
    """Issue 3's target for the local T = 8 model: MAE at most 0.03."""
    mae = _fresh_mae("local-T8", fresh)
    assert mae <= 0.03, mae


# -- the general model, the default of `orchestrator run` (issue 10) -----------------------

GENERAL = WEIGHTS / "general.l2w"


def test_auto_picks_the_paper_model_inside_its_envelope_and_the_general_one_elsewhere() -> None:
    from orchestrator.generate import random_geometric

    assert DEFAULT_WEIGHTS == AUTO
    tops = Path(__file__).resolve().parents[1] / "topologies"
    teams = {name: load_topology(tops / f"{name}.json") for name in ("rgg10", "rgg50", "ring10")}
    teams["rgg6"] = random_geometric(6, 0.6, seed=1)  # below local-T8's 9-11 robots
    teams["rgg16"] = random_geometric(16, 0.45, seed=1)
    petersen = [(i, (i + 1) % 5) for i in range(5)] + [(i, i + 5) for i in range(5)]
    petersen += [(i + 5, (i + 2) % 5 + 5) for i in range(5)]
    teams["petersen"] = Topology.build(range(10), petersen)  # 3-regular
    chords = [(i, (i + 1) % 10) for i in range(10)] + [(0, 3), (5, 8)]
    teams["ring+chords"] = Topology.build(range(10), chords)  # inside the degree range
    # a regular team is outside local-T8's envelope (no random input, no hops); inside it,
    # the narrower calibrated error bar decides (agent/weights.py choose_auto)
    want = {"rgg10": "local-T8", "ring10": "general", "rgg6": "general", "rgg16": "general",
            "rgg50": "general", "petersen": "general", "ring+chords": "general"}  # fmt: skip
    for name, topo in teams.items():
        chosen, why, loaded = envelope.resolve(AUTO, topo)
        assert chosen.stem == want[name] and why, name
        assert loaded is not None and loaded.config == load_weights(chosen).config  # for the plan
        if name in ("rgg10", "ring+chords"):
            assert "error bars" in why, why
        outside = envelope.check(topo, load_weights(chosen))["outside"]
        assert not outside, name  # one consistent statement: the chosen model's envelope holds
    given = envelope.resolve(WEIGHTS / "local-T4.l2w", teams["rgg50"])
    assert given[1] is None and given[2] is None


def test_the_general_model_records_its_envelope() -> None:
    w = load_weights(GENERAL)
    assert w.config.output == "log" and w.config.readout == "local"
    env = w.envelope
    assert env is not None and env["sizes"] == [4, 100]
    assert env["families"][:3] == ["rgg", "er", "ws"] and env["mean_degree"][1] >= 14.0
    # the GRU: the epoch-57 GRU of the mix, fine-tuned on the mix and the formations
    assert w.provenance["train_data"]["family"] == "mixf"
    assert w.provenance["training"]["init"] == "weights/general.l2w"
    # the readouts were fitted on the mix and the formations, held-out families not among them
    assert w.provenance["head"]["train_data"]["family"] == "mixf"
    assert {"lattice", "line", "ring", "star"} <= set(env["families"])
    assert not {"tree", "clusters"} & set(env["families"])
    assert w.interval is not None and w.interval.level == 0.9
    assert "log_size" in w.config.features  # robots are told the team size (--team-size)
    # session 7: both readouts read the hop profile; the agreement pools the team readout
    assert w.config.readout_inputs == ("hops",) and w.config.team_readout
    assert w.provenance["head"]["history"] and w.provenance["head"]["team_history"]


def test_the_general_model_says_when_a_team_has_a_shape_its_calibration_never_saw() -> None:
    """Random trees of 25-100 (a held-out family: 20-30 % leaves more than a line, far fewer
    than a star) are outside by shape; the trained formations of the same sizes are not
    (docs/trust.md measures how often either way)."""
    from agent import formations

    w = load_weights(GENERAL)
    assert w.interval is not None and w.interval.shape is not None
    rng = np.random.default_rng(24)
    for n in (25, 50, 100):
        for _ in range(5):
            tree = formations.draw("tree", n, rng)[0]
            assert any("shape" in r for r in outside_reasons(tree, w)), n
        for fam in ("lattice", "platoon", "line", "ring", "star"):
            adj = formations.draw(fam, n, rng)[0]
            assert not any("shape" in r for r in outside_reasons(adj, w)), (fam, n)


def test_the_envelope_warning_fires_for_the_paper_model_not_the_general_one() -> None:
    rgg50 = load_topology(Path(__file__).resolve().parents[1] / "topologies" / "rgg50.json")
    assert envelope.check(rgg50, load_weights(WEIGHTS / "local-T8.l2w"))["outside"]
    assert not envelope.check(rgg50, load_weights(GENERAL))["outside"]


# a loose bound per size bucket on 30 fresh rgg graphs (seed 99), for the local and the
# agreed estimate: the shipped file (session 7: hop-profile readouts and a team readout)
# measured median relative error 0.004 / 0.002 (local / agreed) at 6 robots, 0.107 / 0.063
# at 20, 0.127 / 0.090 at 50, 0.213 / 0.111 at 100; the bounds leave room for a retrained
# file of the same quality and fail for a worse one: session 6's file (0.021 / 0.021,
# 0.158 / 0.155, 0.241 / 0.221, 0.284 / 0.315: its agreed estimate fails from 20 up), the
# session-4 general model (0.84, 0.70, 0.52, 0.60) and the paper's local-T8 (0.94 at 6, 0.89
# at 20, 7.3 at 50, 25 at 100).
BOUND = {6: (0.1, 0.1), 20: (0.25, 0.15), 50: (0.3, 0.18), 100: (0.4, 0.2)}


@pytest.mark.parametrize("size", sorted(BOUND))
def test_the_general_model_stays_within_a_loose_bound(size: int) -> None:
    sets = fresh_sets(SizeConfig(sizes=(size,), family=("rgg",), count_per_size=30, seed=99))
    gs = sets[("rgg", size)]
    local, agreed = gnn_estimator(GENERAL)(gs.adj[size], np.arange(len(gs.lam2[size])))
    for est, bound in zip((local, agreed), BOUND[size], strict=True):
        med, _, _ = rel_stats(est, gs.lam2[size])
        assert med <= bound, (size, med)
    assert np.all(local > 0) and np.all(agreed > 0)
