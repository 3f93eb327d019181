"""A robot's pure round and agreement logic (agent/rounds.py), with no zenoh: a team stepped
in memory, every message encoded and offered to the receivers' inboxes as the runtime does,
equals the batch form (agent/simulate.py); the agreement ends with every robot holding the
same bits; a missing neighbour is late, dead or dropped as docs/protocol.md says."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from agent import keys, wire
from agent.algorithms import make_algorithm
from agent.config import AgentConfig, parse_args
from agent.faults import drop_predicate
from agent.hops import hop_features
from agent.inputs import random_inputs
from agent.model import NumpyGNN
from agent.rounds import Agreement, ModelRounds, RoundRecords, Tokens, heard_all
from agent.simulate import Heard, agreed, ball_sizes, classical_run, gnn_readouts, gnn_states
from agent.weights import load_weights
from orchestrator.generate import random_geometric

REPO = Path(__file__).resolve().parents[2]
RUN = "mem"


def never(n: str, t: int) -> bool:
    return False


class Member:
    """One robot's pure side, as agent/runtime.py `Robot` builds it."""

    def __init__(self, cfg: AgentConfig, weights: object) -> None:
        self.cfg = cfg
        self.algo = make_algorithm(cfg, weights)  # type: ignore[arg-type]
        self.neighbors = frozenset(cfg.neighbors)
        self.inbox = wire.Inbox(
            run=RUN,
            neighbors=self.neighbors,
            hidden_size=self.algo.hidden_size,
            steps=self.algo.steps,
            drop=drop_predicate(cfg.drop, cfg.seed, cfg.id),
            agree_rounds=cfg.agree_rounds,
            hops=weights is not None and weights.config.uses_hops,  # type: ignore[attr-defined]
        )
        self.model = ModelRounds(self.algo, cfg)
        self.records = RoundRecords(self.neighbors, self.inbox)
        self.fields: list[dict] = []


def make_team(
    adj: np.ndarray, ids: tuple[str, ...], flags: list[str], weights: object = None, p: float = 0
) -> dict[str, Member]:
    team = {}
    for i, rid in enumerate(ids):
        nbrs = [ids[j] for j in np.nonzero(adj[i])[0]]
        argv = ["--id", rid, "--neighbors", ",".join(nbrs), "--run-id", RUN, "--seed", "3"]
        argv += ["--team-size", str(len(ids)), *flags]
        if p:
            argv += [f for n in nbrs for f in ("--drop", f"{n}:{p}")]
        team[rid] = Member(parse_args(argv), weights)
    return team


def step_model_rounds(team: dict[str, Member]) -> None:
    """Rounds 0..T-1 in memory: put, offer to every neighbour's inbox, step, record."""
    steps = next(iter(team.values())).model.steps
    for t in range(steps):
        for m in team.values():
            m.inbox.advance(t)
        for rid, m in team.items():
            payload = wire.encode(m.model.message(t))
            for n in m.neighbors:
                team[n].inbox.offer(keys.state(RUN, rid), payload)
        for m in team.values():
            got = m.inbox.states(t)
            m.model.step(t, got, set(m.neighbors), m.inbox.balls(t))
            m.fields.append(m.model.fields(t))


def graph(n: int, seed: int) -> tuple[np.ndarray, tuple[str, ...]]:
    topo = random_geometric(n, 0.5, seed=seed)
    return topo.adjacency(), topo.ids


@pytest.mark.parametrize("name", ["local-T4", "general"])  # general: a hop model, T = 16
@pytest.mark.parametrize("p", [0.0, 0.25], ids=["clean", "drop"])
def test_a_team_stepped_in_memory_equals_the_batch_form(name: str, p: float) -> None:
    weights = load_weights(REPO / "weights" / f"{name}.l2w")
    adj, ids = graph(9, seed=4)
    team = make_team(adj, ids, ["--weights", str(REPO / "weights" / f"{name}.l2w")], weights, p)
    step_model_rounds(team)
    model, steps = NumpyGNN(weights), weights.config.steps
    heard = Heard(ids, adj, seed=3, drop_p=p)
    rand = random_inputs(3, ids, weights.config.random_inputs) if model.uses_random else None
    h = gnn_states(model, heard, steps, rand)
    np.testing.assert_allclose([team[r].model.h for r in ids], h, rtol=1e-12, atol=1e-12)
    local, _ = gnn_readouts(model, heard, steps, rand)
    want = [float(model.to_estimate(x)) for x in local]
    got = [team[r].fields[-1]["estimate"] for r in ids]
    np.testing.assert_allclose(got, want, rtol=1e-12)
    assert any(team[r].inbox.injected for r in ids) == (p > 0)


def test_the_learned_model_logs_a_partial_estimate_every_round_with_padded_hops() -> None:
    weights = load_weights(REPO / "weights" / "general.l2w")
    adj, ids = graph(8, seed=2)
    team = make_team(adj, ids, ["--weights", str(REPO / "weights" / "general.l2w")], weights)
    step_model_rounds(team)
    model, steps = NumpyGNN(weights), weights.config.steps
    heard, deg = Heard(ids, adj), adj.sum(axis=1)
    for t in (0, 2, steps - 1):
        h = gnn_states(model, heard, t + 1, size=len(ids))
        sizes = ball_sizes(heard, t + 1)  # s_1..s_{t+1}, padded with s_{t+1} (protocol.md)
        padded = np.concatenate([sizes, np.repeat(sizes[:, -1:], steps - t - 1, axis=1)], 1)
        want = [
            model.estimate_local(h[k], hop_features(padded[k], len(ids), deg[k]))
            for k in range(len(ids))
        ]
        got = [team[r].fields[t]["estimate"] for r in ids]
        np.testing.assert_allclose(got, want, rtol=1e-12)
        assert all(team[r].fields[t]["partial"] == (t < steps - 1) for r in ids)


def test_the_classical_estimator_in_memory_equals_its_batch_form() -> None:
    adj, ids = graph(9, seed=6)
    team = make_team(adj, ids, ["--estimator", "classical", "--rounds", "30"], p=0.2)
    step_model_rounds(team)
    m0 = team[ids[0]]
    heard = Heard(ids, adj, seed=3, drop_p=0.2)
    starts = [float(team[r].algo.start(team[r].cfg)[0]) for r in ids]
    est = classical_run(m0.algo, heard, starts)
    np.testing.assert_allclose([team[r].fields[-1]["estimate"] for r in ids], est, rtol=1e-12)
    assert all("partial" not in f for r in ids for f in team[r].fields)


def agree_in_memory(
    team: dict[str, Member],
    values: dict[str, float],
    lost: frozenset[tuple[str, str, int]] = frozenset(),
) -> tuple[dict[str, Agreement], dict[str, list[dict]]]:
    """The agreement rounds in memory; ``lost``: (sender, receiver, round) not delivered."""
    first = next(iter(team.values()))
    steps, rounds = first.algo.steps, first.cfg.agree_rounds
    agrees = {r: Agreement(r, values[r], len(m.neighbors), float) for r, m in team.items()}
    records: dict[str, list[dict]] = {r: [] for r in team}
    active = set(team)
    for t in range(steps, steps + rounds):
        for r in active:
            team[r].inbox.advance(t)
        for r in sorted(active):
            payload = wire.encode(agrees[r].message(RUN, t))
            for n in team[r].neighbors:
                if (r, n, t) not in lost:
                    team[n].inbox.offer(keys.state(RUN, r), payload)
        for r in sorted(active):
            m, fin = team[r], team[r].inbox.finished_before
            got = m.inbox.states(t)
            rec = m.records.fields("agree", t, got, set(m.neighbors), fin, 0.0)
            rec.update(agrees[r].step(got, m.inbox.take_late(), bool(rec["late"])))
            records[r].append(rec)
        for r in [r for r in active if agrees[r].done]:  # the final message, then stop
            payload = wire.encode(agrees[r].message(RUN, t + 1))
            for n in team[r].neighbors:
                team[n].inbox.offer(keys.state(RUN, r), payload)
            active.discard(r)
        if not active:
            break
    return agrees, records


def eccentricity(adj: np.ndarray, k: int) -> int:
    reach, e = {k}, 0
    while len(reach) < len(adj):
        reach |= {int(j) for i in reach for j in np.nonzero(adj[i])[0]}
        e += 1
    return e


def test_the_agreement_ends_with_the_mean_on_every_robot_bit_for_bit() -> None:
    adj, ids = graph(12, seed=9)
    team = make_team(adj, ids, ["--estimator", "classical", "--rounds", "5"])
    values = {r: float(np.sin(k) + 2) for k, r in enumerate(ids)}  # any readouts
    agrees, records = agree_in_memory(team, values)
    want = agreed(np.array([values[r] for r in ids]), Heard(ids, adj), float)
    assert {agrees[r].agreed() for r in ids} == {want[0]}  # one value, bit for bit
    assert want[0] == float(np.mean([values[r] for r in sorted(ids)]))
    for k, r in enumerate(ids):  # quiet after its eccentricity + 1 rounds
        assert len(records[r]) == eccentricity(adj, k) + 1
        assert records[r][-1]["final"] and records[r][-1]["known"] == len(ids)
        assert not any(rec["final"] for rec in records[r][:-1])


def test_the_agreement_learns_hop_levels_and_proves_the_bound_from_them() -> None:
    """Fault-free, a pair first learnt in agreement round k is of a robot k hops away, so each
    robot's `upper_bound` is agent/bounds.py's bound from its own levels, and the least over
    the team is `team_bound`; without the team size, or with fewer pairs, there is none."""
    from agent.bounds import hop_distances, level_bound, team_bound

    adj, ids = graph(14, seed=4)
    team = make_team(adj, ids, ["--estimator", "classical", "--rounds", "5"])
    agrees, _ = agree_in_memory(team, {r: 1.0 for r in ids})
    dist, deg = hop_distances(adj), adj.sum(axis=1)
    order = sorted(range(len(ids)), key=lambda k: ids[k])  # the ids' sorted order
    for k, r in enumerate(ids):
        assert agrees[r].clean
        assert [agrees[r].hops[ids[j]] for j in range(len(ids))] == dist[k].tolist()
        assert agrees[r].upper_bound(len(ids)) == pytest.approx(
            level_bound(dist[k][order], deg[order]), rel=1e-12
        )
    bounds = [agrees[r].upper_bound(len(ids)) for r in ids]
    assert min(bounds) == pytest.approx(team_bound(adj), rel=1e-12)
    assert agrees[ids[0]].upper_bound(None) is None
    assert agrees[ids[0]].upper_bound(len(ids) + 1) is None  # a robot it never heard of


def test_a_missing_agreement_message_is_late_unsettles_and_is_learnt_when_it_comes() -> None:
    adj = np.array([[0, 1, 0], [1, 0, 1], [0, 1, 0]])  # a line a - b - c
    ids = ("a", "b", "c")
    team = make_team(adj, ids, ["--estimator", "classical", "--rounds", "5"])
    values = {"a": 1.0, "b": 2.0, "c": 6.0}
    agrees, records = agree_in_memory(team, values, lost=frozenset({("c", "b", 5)}))  # round T = 5
    first = records["b"][0]
    assert first["heard"] == ["a"] and first["missing"] == ["c"] and first["late"] == ["c"]
    assert first["settled"] is False and first["final"] is False
    assert {agrees[r].agreed() for r in ids} == {3.0}  # the mean, once c's value got through
    assert not agrees["b"].clean and agrees["b"].upper_bound(3) is None  # its levels may lie
    assert not agrees["a"].clean  # b's unsettled message reached a: a's level of c came late


def test_a_silent_neighbour_is_late_dead_or_dropped_as_documented() -> None:
    inbox = wire.Inbox(
        run=RUN, neighbors=frozenset("bcd"), hidden_size=6, steps=4,
        drop=lambda sender, t: (0,) if sender == "d" else (),  # rule 0 drops d
    )  # fmt: skip
    book = RoundRecords(frozenset("bcd"), inbox)
    inbox.advance(0)
    inbox.offer(keys.state(RUN, "d"), wire.encode(wire.State(RUN, "d", 0, np.zeros(6))))
    got: dict[str, object] = {}
    alive = {"b", "d"}  # c's token is gone
    rec = book.fields("round", 0, got, alive, never, 1.0)
    assert rec["missing"] == ["b", "c", "d"] and rec["late"] == ["b"] and rec["dead"] == ["c"]
    assert rec["injected"] == [["d", 0, (0,)]] and rec["dropped"] == {"injected": 1}
    dropped = inbox.discarded(0)
    assert not heard_all(0, "bcd", got, dropped, alive, never)  # b is alive, not heard
    assert heard_all(0, "bcd", {"b": 1}, dropped, alive, never)  # c dead, d dropped
    assert heard_all(0, "bcd", got, dropped, alive, lambda n, t: n == "b")  # b finished
    assert book.fields("round", 1, got, alive, never, 1.0)["dropped"] == {}  # counted once


def test_tokens_mark_a_neighbour_dead_once_going_and_revive_it() -> None:
    inbox = wire.Inbox(run=RUN, neighbors=frozenset("bc"), hidden_size=6, steps=4)
    tokens = Tokens(RUN, frozenset("bc"), inbox)
    assert tokens.seen(keys.alive(RUN, "b"), True) is None
    assert tokens.waiting() == {"unseen": ["c"], "not_ready": ["b"]}
    tokens.seen(keys.alive(RUN, "x"), True)  # not a neighbour: ignored
    assert tokens.alive == {"b"} and not tokens.may_start(autostart=True)
    tokens.seen(keys.ready(RUN, "b"), True)
    assert tokens.may_start(autostart=True) and not tokens.may_start(autostart=False)
    tokens.go()  # c never came: dead
    assert inbox.dead == {"c"}
    tokens.seen(keys.alive(RUN, "b"), False)
    assert inbox.dead == {"b", "c"}
    inbox.advance(2)
    assert tokens.seen(keys.alive(RUN, "b"), True) == {"type": "revived", "robot": "b", "round": 2}
    assert inbox.dead == {"c"}


def test_the_classical_max_consensus_reaches_the_max_degree_on_every_robot() -> None:
    """agent/classical.py: m_i = max(m_i, max over the heard of m_j): after a diameter's worth
    of rounds every robot holds the team's largest degree (and before, the largest within t
    hops)."""
    adj, ids = graph(10, seed=3)
    team = make_team(adj, ids, ["--estimator", "classical", "--rounds", "12"])
    step_model_rounds(team)
    m = [team[r].model.h[3] for r in ids]  # h = [x, g(t-1), g(t-2), m, e, r]
    assert m == [float(adj.sum(axis=1).max())] * len(ids)


def test_a_state_read_before_its_senders_token_is_back_counts_once_the_token_is() -> None:
    """Over a new link a state can be read before the token that revives its sender: the
    inbox holds a dead sender's last states and offers them again when its token is back."""
    inbox = wire.Inbox(run=RUN, neighbors=frozenset("bc"), hidden_size=6, steps=4)
    tokens = Tokens(RUN, frozenset("bc"), inbox)
    for n in "bc":
        tokens.seen(keys.alive(RUN, n), True)
    tokens.go()
    tokens.seen(keys.alive(RUN, "b"), False)
    inbox.advance(2)
    for t in (1, 2, 3):  # a past round's, this round's, the next one's
        inbox.offer(keys.state(RUN, "b"), wire.encode(wire.State(RUN, "b", t, np.full(6, t))))
    assert dict(inbox.dropped) == {"dead": 3} and "b" not in inbox.states(2)
    tokens.seen(keys.alive(RUN, "b"), True)
    assert dict(inbox.dropped) == {"stale": 1}  # each counted once, as what it is
    np.testing.assert_array_equal(inbox.states(2)["b"], np.full(6, 2.0))
    np.testing.assert_array_equal(inbox.states(3)["b"], np.full(6, 3.0))
    tokens.seen(keys.alive(RUN, "c"), False)  # c dies for good: its states stay dropped
    inbox.offer(keys.state(RUN, "c"), wire.encode(wire.State(RUN, "c", 2, np.zeros(6))))
    assert inbox.dropped["dead"] == 1 and "c" not in inbox.states(2)
