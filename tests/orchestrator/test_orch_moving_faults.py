"""Faults on a moving team over real processes (orchestrator/moving.py, agent/moving.py):
the team of tests/orchestrator/fixtures/pass5.json, robot a passing along the line b-c-d-e
(pass5.csv). A kill, a stall, a delay, a drop and a partition mean what they mean on a
static team, on the links of each round: a killed robot is not waited for by its later
neighbours, a stalled or delayed robot is late or slow at its neighbours of those rounds, a
drop or a cut drops only states on links of their round (a state off its round's graph is
the gate's ``off_link``, never a fault's), and the summary scores against the last round's
graph less the lost robots and the links still cut. The links: every robot's logged
neighbours per round are the world's (test_orch_moving.py); faults are planned on the
links of every round (`moving.union_topology`)."""

from __future__ import annotations

import statistics
from pathlib import Path

import pytest
from test_orch_moving import TEAM, exact, neighbours, rounds_of

from agent.trajectory import read_trajectory
from agent.world import Timeline, timeline
from orchestrator.faults import FaultError, parse_flag
from orchestrator.formats import load_topology
from orchestrator.options import AUTO
from orchestrator.team import Team
from orchestrator.testing import TeamFactory

#: rounds of 400 ms (a stall, a delay and a slow machine fit in one) on pass5-slow.csv,
#: pass5.csv at half the speed: the same graph per round as test_orch_moving.py's at 200 ms
PERIOD_MS, ROUNDS = 400.0, 16
SLOWED = Path(__file__).resolve().parent / "fixtures" / "pass5-slow.csv"


def world(rounds: int) -> Timeline:
    topo = load_topology(TEAM)
    assert topo.range is not None
    paths = read_trajectory(SLOWED, topo.ids)
    return timeline(paths, topo.ids, topo.range, PERIOD_MS / 1e3, rounds)


def moving(team: TeamFactory, *flags: tuple[str, str], **options: object) -> Team:
    """A flood team on pass5, moving, with the faults of ``flags`` ((kind, value) pairs)."""
    opts = {"estimator": "flood", "weights": AUTO, "rounds": ROUNDS, "period_ms": PERIOD_MS}
    made = team(TEAM, picture=False, **{**opts, **options})
    for kind, value in flags:
        made.add(parse_flag(kind, value))
    return made.move(motion="trajectory", trajectory=SLOWED)


def linked_rounds(rid: str, other: str, rounds: range) -> list[int]:
    tl = world(ROUNDS)
    return [t for t in rounds if other in neighbours(tl, rid, t)]


def test_faults_are_planned_on_every_link_the_team_ever_has(team: TeamFactory) -> None:
    plan = moving(
        team,
        ("drop", "robot=*,p=20%"),
        ("partition", "groups=a:b/c:d:e,from=12"),
        ("drop", "link=a:e,p=1"),  # linked in rounds 6-9 only
    ).plan()
    # 7 links in some round: a-b, a-c, a-d, a-e, b-c, c-d, d-e
    assert plan.lines[0].endswith("--drop on 14 receiving ends")
    assert plan.lines[1].endswith("--drop p=1 on both ends of 4 links across the cut")
    assert {r.sender for r in plan.agents["a"].drop} == {"b", "c", "d", "e"}
    with pytest.raises(FaultError, match="there is no link b-d"):  # never linked
        moving(team, ("drop", "link=b:d,p=1")).plan()


@pytest.mark.slow
def test_a_killed_robot_is_not_waited_for_by_its_later_neighbours(team: TeamFactory) -> None:
    """e dies at round 2; d is its neighbour in every round, a in rounds 6-9 (after the
    kill): neither waits for it (its token is gone: ``dead``, never ``late``), and the
    survivors are scored against the last round's graph without e, exactly."""
    tl = world(ROUNDS)
    s = moving(team, ("kill", "robot=e,round=2")).run()
    assert s.status == "ok" and s.lost == ["e"], s.to_dict()
    assert s.robot("e")["status"] == "killed"
    logs = rounds_of(s.to_dict())
    waits = []
    for rid in ("a", "d"):
        later = linked_rounds(rid, "e", range(3, ROUNDS))
        assert later, rid
        for rec in logs[rid]:
            assert rec["neighbors"] == neighbours(tl, rid, rec["round"]), (rid, rec)
            if rec["round"] in later:
                assert "e" in rec["dead"] and "e" not in rec["late"], (rid, rec)
                waits.append(rec["duration_ms"])
    assert linked_rounds("a", "e", range(ROUNDS)) == [6, 7, 8, 9]
    # waiting for e would last to the end of each round's period (400 ms)
    assert statistics.median(waits) < PERIOD_MS / 2, waits
    final = dict(s.to_dict()["scored_against"])
    survivors = ("a", "b", "c", "d")
    links = tuple(lk for lk in tl.links[-1] if "e" not in lk)
    assert [g["robots"] for g in final["groups"]] == [list(survivors)]
    assert final["groups"][0]["lambda2"] == pytest.approx(exact(survivors, links), abs=1e-12)
    assert s["true_lambda2"] == pytest.approx(exact(tl.ids, tl.links[-1]), abs=1e-12)
    for rid in survivors:
        assert s.robot(rid)["estimate"] == pytest.approx(exact(survivors, links), abs=1e-9)
    # the timeline's truth drops e from round 2 on (the first round it did not complete);
    # once settled, the survivors (e buried by its tombstone) hold exactly that truth
    rows = s.timeline
    assert rows is not None and rows.robots[1] == 5 and rows.robots[3] == 4
    for r in range(2, ROUNDS):
        kept = tuple(lk for lk in tl.links[r] if "e" not in lk)
        assert rows.lambda2[r] == pytest.approx(exact(survivors, kept), abs=1e-9), r
    assert rows.settled[-1] and rows.agreed[-1] == pytest.approx(rows.lambda2[-1], abs=1e-9)


@pytest.mark.slow
def test_a_stalled_robot_is_late_at_its_neighbours_of_those_rounds(team: TeamFactory) -> None:
    """c freezes at round 4 for 700 ms (its neighbours then: a, b, d): each of them misses
    it as ``late`` in round 4, and hears it again in every round it is linked to it from
    round 8 on (a regains c in round 10); the flood ends exact on the last graph."""
    tl = world(ROUNDS)
    s = moving(team, ("stall", "robot=c,round=4,ms=700"), lease_ms=4000).run()
    assert s.status == "ok" and s.lost == [], s.to_dict()
    logs = rounds_of(s.to_dict())
    assert neighbours(tl, "c", 4) == ["a", "b", "d"]
    for rid in ("a", "b", "d"):
        rec = logs[rid][4]
        assert "c" in rec["late"] and "c" not in rec["dead"], (rid, rec)
        for rec in logs[rid][8:]:
            assert ("c" in rec["heard"]) == ("c" in neighbours(tl, rid, rec["round"])), rec
    assert 10 in linked_rounds("a", "c", range(8, ROUNDS))
    truth = exact(tl.ids, tl.links[-1])
    assert all(s.robot(r)["estimate"] == pytest.approx(truth, abs=1e-9) for r in tl.ids)


@pytest.mark.slow
def test_a_delayed_robot_slows_the_rounds_of_its_neighbours_of_those_rounds(
    team: TeamFactory,
) -> None:
    """d's outgoing states are held 150 ms in rounds 2-8: each robot linked to d in such a
    round waits for it (and hears it: the period is 400 ms); b, never linked to d, does not."""
    s = moving(team, ("delay", "robot=d,ms=150,from=2,until=9")).run()
    assert s.status == "ok", s.to_dict()
    logs = rounds_of(s.to_dict())
    slowed = []
    for rid in ("a", "c", "e"):
        for t in linked_rounds(rid, "d", range(2, 9)):
            rec = logs[rid][t]
            assert "d" in rec["heard"], (rid, rec)
            slowed.append(rec["duration_ms"])
    assert len(linked_rounds("a", "d", range(2, 9))) == 4  # rounds 4, 5, 6 and 8
    free = [rec["duration_ms"] for rec in logs["b"][2:9]]
    assert statistics.median(slowed) >= 100, slowed
    assert statistics.median(free) < 100, free


@pytest.mark.slow
def test_drops_and_a_cut_count_only_states_on_links_of_their_round(team: TeamFactory) -> None:
    """Link a-d dropped (p = 1) in rounds 4-9 and the team cut into a,b | c,d,e from round
    12: the faults drop exactly the states of their links in the rounds those links are in
    the world (a-d is not in round 7, a-e not after round 9: their states there are
    ``off_link``, the gate's, credited to no fault); the summary scores the last graph with
    the cut links out: a, b and c-d-e."""
    tl = world(ROUNDS)
    s = moving(
        team, ("drop", "link=a:d,p=1,from=4,until=10"), ("partition", "groups=a:b/c:d:e,from=12")
    ).run()
    assert s.status == "ok", s.to_dict()

    def expected(pairs: list[tuple[str, str]], rounds: range) -> set[tuple[str, str, int]]:
        both = [*pairs, *((b, a) for a, b in pairs)]
        return {(r, x, t) for r, x in both for t in rounds if x in neighbours(tl, r, t)}

    by_link = expected([("a", "d")], range(4, 10))
    assert {t for _, _, t in by_link} == {4, 5, 6, 8, 9}
    by_cut = expected([("a", "c"), ("a", "d"), ("a", "e"), ("b", "c")], range(12, ROUNDS))
    logged: dict[int, set[tuple[str, str, int]]] = {0: set(), 1: set()}
    for rid, records in rounds_of(s.to_dict()).items():
        for rec in records:
            for sender, rnd, _ in rec.get("injected", []):
                on_a_d = {rid, sender} == {"a", "d"} and 4 <= rnd < 10
                logged[0 if on_a_d else 1].add((rid, sender, rnd))
    assert logged[0] <= by_link and logged[1] <= by_cut
    # every one of them arrived (a late state is stale, not dropped): allow two on a slow box
    assert len(logged[0]) >= len(by_link) - 2 and len(logged[1]) >= len(by_cut) - 2
    credits = [
        [e for e in f["fired"] if "dropped" in e][0]["dropped"] for f in s.to_dict()["faults"]
    ]
    assert credits == [len(logged[0]), len(logged[1])]
    groups = [g["robots"] for g in s.to_dict()["scored_against"]["groups"]]
    assert sorted(groups) == [["a"], ["b"], ["c", "d", "e"]]


def test_a_moving_runs_link_faults_need_netns_as_a_static_ones_do(team: TeamFactory) -> None:
    with pytest.raises(FaultError, match="link-down changes the network itself: it needs --netns"):
        moving(team, ("link-down", "link=a:e,from=6,until=8")).plan()


@pytest.mark.slow
def test_a_learned_model_in_windows_takes_a_kill_past_its_t(team: TeamFactory) -> None:
    """The test weights' T = 4, run in two windows (--rounds 8): a kill at round 5 lies in
    the second window, and c, linked to b in every round, finds it dead from then on."""
    s = (
        team(TEAM, picture=False, rounds=8, period_ms=PERIOD_MS)
        .kill("b", at_round=5)
        .move(motion="trajectory", trajectory=SLOWED)
        .run()
    )
    assert s.status == "ok" and s.lost == ["b"], s.to_dict()
    logs = rounds_of(s.to_dict())
    assert [r["round"] for r in logs["c"]] == list(range(8))
    assert [r["window"] for r in logs["c"]] == [0] * 4 + [1] * 4
    assert all("b" in r["dead"] and "b" not in r["late"] for r in logs["c"][5:])
