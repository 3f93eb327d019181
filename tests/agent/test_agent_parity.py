"""A fault-free distributed run equals the batched torch model, robot by robot (issue 4, point 4).

Ten real agent processes on the 10-robot topology of conftest.py, linked peer to peer along
the graph, each also dialling a router in the test process that stands in for the
orchestrator: it waits for every ``ready`` token, declares ``start`` and gathers the results.
"""

from __future__ import annotations

import numpy as np
import pytest
from agent_harness import TEN_EDGES, WAIT_S, AgentHarness, Router, poll_for, torch_estimates

from agent.model import NumpyGNN
from agent.weights import load_weights

N = 10
#: a fault-free run: a 10 s lease, so that a loaded machine starving zenoh's keep-alives for a
#: second cannot expire a link and make a neighbour dead for a round (the numbers would differ)
COMMON = ["--round-timeout-ms", "60000", "--ready-timeout-s", "120", "--lease-ms", "10000"]


def test_numpy_model_matches_torch_in_process(make_weights) -> None:
    for readout in ("local", "global"):
        path = make_weights(4, readout, seed=3)
        ours = NumpyGNN(load_weights(path)).run_graph(_adjacency())
        np.testing.assert_allclose(ours, torch_estimates(path, N, TEN_EDGES), atol=1e-5)


def _adjacency() -> np.ndarray:
    a = np.zeros((N, N))
    for u, v in TEN_EDGES:
        a[u, v] = a[v, u] = 1.0
    return a


def _distances() -> np.ndarray:
    a = _adjacency() > 0
    d = np.full((N, N), N)
    for s in range(N):
        d[s, s], frontier, k = 0, {s}, 0
        while frontier:
            k += 1
            frontier = {int(w) for v in frontier for w in np.flatnonzero(a[v]) if d[s, w] == N}
            for w in frontier:
                d[s, w] = k
    return d


def _eccentricities() -> list[int]:
    return [int(x) for x in _distances().max(axis=1)]


def _ball(i: int, k: int) -> int:
    return int((_distances()[i] <= k).sum())


def _run_team(team: AgentHarness, router: Router, weights) -> None:
    team.spawn_graph(N, TEN_EDGES, weights, COMMON, router=router.endpoint)
    ids = [f"r{i}" for i in range(N)]
    poll_for(lambda: router.all_ready(ids), what="every robot's ready token")
    assert not any(r.has("round") for r in team.robots.values()), "a round before start"
    router.start()
    codes = team.wait_all(WAIT_S)
    assert codes == {rid: 0 for rid in ids}, [r.stderr.read_text() for r in team.robots.values()]
    poll_for(lambda: len(router.results) == N, what="every robot's result")


@pytest.mark.parametrize("steps", [2, 4, 8])
def test_local_readout_equals_batched_model(
    team: AgentHarness, router: Router, make_weights, steps
):
    weights = make_weights(steps, "local", seed=steps)
    _run_team(team, router, weights)
    expected = torch_estimates(weights, N, TEN_EDGES)
    ecc = _eccentricities()
    agreed = set()
    for i in range(N):
        robot = team.robots[f"r{i}"]
        final = robot.final()
        # flooding: the set stops growing after ecc rounds; the next, quiet round ends it
        assert final["status"] == "done" and final["rounds_completed"] == steps + ecc[i] + 1
        assert final["dropped"] == {}
        rounds = [r for r in robot.records() if r["type"] == "round"]
        assert [r["round"] for r in rounds] == list(range(steps))
        assert all(r["missing"] == [] for r in rounds)
        assert abs(final["estimate"] - expected[i]) <= 1e-5, (i, final["estimate"], expected[i])
        assert abs(router.results[f"r{i}"].estimate - expected[i]) <= 1e-5
        agree = [r for r in robot.records() if r["type"] == "agree"]
        assert [r["round"] for r in agree] == list(range(steps, steps + ecc[i] + 1))
        assert [r["known"] for r in agree] == [_ball(i, k + 1) for k in range(ecc[i] + 1)]
        assert final["agreed_over"] == N and router.results[f"r{i}"].agreed == final["agreed"]
        agreed.add(final["agreed"])
    assert len(agreed) == 1  # every robot the same bits
    assert abs(agreed.pop() - float(np.mean(expected))) <= 1e-5


@pytest.mark.parametrize("pool", ["mean", "readout_mean"])
def test_global_readout_applied_to_gathered_states(
    team: AgentHarness, router: Router, make_weights, pool: str
):
    weights = make_weights(4, "global", seed=11, pool=pool)
    _run_team(team, router, weights)
    for robot in team.robots.values():
        assert robot.final()["estimate"] is None
    results = [router.results[f"r{i}"] for i in range(N)]
    assert all(r.estimate is None and r.readout == "global" for r in results)
    team_estimate = NumpyGNN(load_weights(weights)).readout_global([r.h for r in results])
    expected = torch_estimates(weights, N, TEN_EDGES)
    assert abs(team_estimate - float(np.asarray(expected).reshape(-1)[0])) <= 1e-5
    # a readout_mean pool is a mean of per-robot readouts: the robots agree on it themselves
    agreed = {r.agreed for r in results}
    if pool == "readout_mean":
        assert len(agreed) == 1 and abs(agreed.pop() - team_estimate) <= 1e-9  # type: ignore
    else:
        assert agreed == {None} and all(r.agreed_over == 0 for r in results)
