"""A moving team over real processes (orchestrator/moving.py, agent/moving.py): robot a of
tests/orchestrator/fixtures/pass5.json follows pass5.csv along the line b-c-d-e, gains
neighbours it never had (c, d, e), loses its first one (b) and regains two it lost (c, d);
every robot's round records show the world's neighbours of every round, at both ends of
every link in the same round (agent/world.py `timeline`, computed here from
the same files), every one of them heard; the flood is exact (1e-9) on the final graph
within D + 1 rounds of the last change; the classical estimator runs to its end."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import scipy.linalg
from conftest import REPO, cli

from agent.trajectory import read_trajectory
from agent.world import Timeline, timeline
from orchestrator.formats import load_topology
from orchestrator.options import AUTO
from orchestrator.results.report import format_report as summary_report
from orchestrator.testing import TeamFactory

FIXTURES = Path(__file__).resolve().parent / "fixtures"
#: pass5-slow.csv is pass5.csv at half the speed: at 400 ms a round each round's graph is
#: pass5.csv's at 200 ms, and a round has room for a loaded machine (at 200 ms, 5 robots on 2
#: busy cores missed states)
TEAM, TRAJECTORY = FIXTURES / "pass5.json", FIXTURES / "pass5-slow.csv"
PERIOD_MS, ROUNDS = 400.0, 20


def world(rounds: int) -> Timeline:
    topo = load_topology(TEAM)
    assert topo.range is not None
    paths = read_trajectory(TRAJECTORY, topo.ids)
    return timeline(paths, topo.ids, topo.range, PERIOD_MS / 1e3, rounds)


def exact(ids: tuple[str, ...], links: tuple[tuple[str, str], ...]) -> float:
    k = {r: i for i, r in enumerate(ids)}
    a = np.zeros((len(ids), len(ids)))
    for u, v in links:
        a[k[u], k[v]] = a[k[v], k[u]] = 1.0
    return float(np.sort(scipy.linalg.eigvalsh(np.diag(a.sum(1)) - a))[1])


def diameter(ids: tuple[str, ...], links: tuple[tuple[str, str], ...]) -> int:
    nbrs: dict[str, set[str]] = {r: set() for r in ids}
    for u, v in links:
        nbrs[u].add(v)
        nbrs[v].add(u)
    far = 0
    for s in ids:
        dist, todo = {s: 0}, [s]
        while todo:
            u = todo.pop(0)
            for w in nbrs[u] - dist.keys():
                dist[w] = dist[u] + 1
                todo.append(w)
        far = max(far, *dist.values())
    return far


def rounds_of(summary: dict) -> dict[str, list[dict]]:
    out = {}
    for rid, r in summary["robots"].items():
        lines = Path(r["log"]).read_text().splitlines()
        out[rid] = [json.loads(ln) for ln in lines if json.loads(ln)["type"] == "round"]
    return out


def neighbours(tl: Timeline, rid: str, r: int) -> list[str]:
    return sorted(b if a == rid else a for a, b in tl.links[r] if rid in (a, b))


def spans(rounds: list[int]) -> list[tuple[int, int]]:
    """Rounds as runs of consecutive ones, (first, last + 1)."""
    out: list[tuple[int, int]] = []
    for r in rounds:
        if out and out[-1][1] == r:
            out[-1] = (out[-1][0], r + 1)
        else:
            out.append((r, r + 1))
    return out


def both_ends_follow_the_world(tl: Timeline, logs: dict[str, list[dict]]) -> None:
    """Every link of some round is in both ends' ``neighbors`` and ``heard`` in exactly the
    rounds the world has it: gained, lost and regained in the very round, at both ends."""
    rounds = len(next(iter(logs.values())))
    for a, b in {lk for links in tl.links[:rounds] for lk in links}:
        world_rounds = [r for r in range(rounds) if (a, b) in tl.links[r]]
        for me, other in ((a, b), (b, a)):
            listed = [rec["round"] for rec in logs[me] if other in rec["neighbors"]]
            heard = [rec["round"] for rec in logs[me] if other in rec["heard"]]
            assert listed == heard == world_rounds, (me, other, spans(listed), spans(heard))


def test_the_fixture_gains_loses_and_regains_links_for_robot_a() -> None:
    tl = world(ROUNDS)
    first, ever = set(neighbours(tl, "a", 0)), set()
    for r in range(ROUNDS):
        ever |= set(neighbours(tl, "a", r))
    assert first == {"b"} and ever - first == {"c", "d", "e"}
    assert "b" not in neighbours(tl, "a", ROUNDS - 1)
    linked = {x: [r for r in range(ROUNDS) if x in neighbours(tl, "a", r)] for x in "cd"}
    assert spans(linked["c"]) == [(3, 6), (10, ROUNDS)]  # lost at 6, regained at 10
    assert spans(linked["d"]) == [(4, 7), (8, ROUNDS)]  # lost at 7, regained at 8
    assert exact(tl.ids, tl.links[-1]) != pytest.approx(exact(tl.ids, tl.links[0]))


@pytest.mark.parametrize("estimator", ["flood", "classical", "gnn"])
@pytest.mark.slow
def test_a_moving_team_hears_the_worlds_neighbours_each_round(
    team: TeamFactory, estimator: str
) -> None:
    # the gnn: the test weights' T = 4 rounds (a:c comes in round 3), no agreement
    rounds = 4 if estimator == "gnn" else ROUNDS
    options = {} if estimator == "gnn" else {"weights": AUTO, "rounds": rounds}
    # the flood on the clock (a round begins at go + r x P), the others in lockstep
    options["lockstep"] = estimator != "flood"
    tl = world(rounds)
    summary = (
        team(TEAM, estimator=estimator, period_ms=PERIOD_MS, **options)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .run()
    )
    assert summary.status == "ok", [w.message for w in summary.warnings]
    logs = rounds_of(summary.to_dict())
    for rid, records in logs.items():
        assert [r["round"] for r in records] == list(range(rounds)), rid
        for rec in records:
            want = neighbours(tl, rid, rec["round"])
            assert rec["neighbors"] == want, (rid, rec["round"])
            assert rec["heard"] == want and rec["late"] == [], (rid, rec)
    both_ends_follow_the_world(tl, logs)
    if estimator != "flood":
        return
    changed = [r for r in range(ROUNDS) if tl.gained[r] or tl.lost[r]]
    settle = changed[-1] + diameter(tl.ids, tl.links[-1])  # D + 1 rounds: last .. last + D
    truth = exact(tl.ids, tl.links[-1])
    assert settle < ROUNDS - 1
    for rid, records in logs.items():
        for rec in records[settle:]:
            assert rec["estimate"] == pytest.approx(truth, abs=1e-9), (rid, rec["round"])
    assert summary.to_dict()["true_lambda2"] == pytest.approx(truth, abs=1e-12)
    rows, track = summary.timeline, summary.tracking
    assert rows is not None and track is not None and summary.motion is not None
    assert summary.motion.motion == "trajectory" and rows.round == tuple(range(ROUNDS))
    assert rows.links == tuple(len(links) for links in tl.links)
    assert rows.lambda2 == pytest.approx([exact(tl.ids, links) for links in tl.links], abs=1e-9)
    assert rows.settled[settle] and rows.robots[settle] == len(tl.ids)
    for r in range(ROUNDS):  # once settled, every robot holds the round's exact value
        if rows.settled[r]:
            assert rows.agreed[r] == pytest.approx(rows.lambda2[r], abs=1e-9), r
    assert track.settled_rounds > 0 and track.settled_rel_error.max < 1e-9
    assert track.changes == tl.changes and track.disconnected_rounds == 0
    assert "tracking (the robots' median estimate per round" in summary_report(summary)


def test_a_moving_plan_dials_every_robot_ever_linked_and_scores_the_last_graph(
    team: TeamFactory,
) -> None:
    tl = world(ROUNDS)
    plan = (
        team(TEAM, estimator="flood", weights=AUTO, rounds=ROUNDS, period_ms=PERIOD_MS)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .plan()
    )
    assert plan.timeline is not None and plan.timeline.links == tl.links
    assert plan.agents["a"].neighbors == ("b", "c", "d", "e")
    assert plan.agents["b"].neighbors == ("a", "c")
    assert all(Path(c.links or "").name == "links.json" for c in plan.agents.values())
    assert plan.topology.links == tl.links[-1]
    static = team(TEAM, estimator="flood", weights=AUTO, rounds=ROUNDS).plan()
    assert static.timeline is None and static.agents["a"].links is None
    assert static.agents["a"].neighbors == ("b",)


@pytest.mark.parametrize(
    ("options", "topology", "message"),
    [
        ({}, TEAM, "--motion needs --period-ms"),
        ({"period_ms": PERIOD_MS, "hosts": "hosts.json"}, TEAM, "--motion does not take --hosts"),
        (
            {"period_ms": PERIOD_MS, "netns": True, "by_hand": ("b",)},
            TEAM,
            "--motion does not take --by-hand",
        ),
        ({"period_ms": PERIOD_MS}, Path("topologies/ring10.json"), "positions and a 'range'"),
    ],
)
def test_what_a_moving_run_does_not_take_is_one_line(
    team: TeamFactory, options: dict, topology: Path, message: str
) -> None:
    moving = team(REPO / topology, estimator="flood", weights=AUTO, **options)
    moving.move(motion="trajectory", trajectory=TRAJECTORY)
    with pytest.raises(ValueError, match=message) as err:
        moving.plan()
    assert "\n" not in str(err.value)


def test_the_cli_runs_a_moving_team_dry() -> None:
    args = ["run", str(TEAM), "--estimator", "flood", "--rounds", "20", "--period-ms", "400",
            "--motion", "trajectory", "--trajectory", str(TRAJECTORY), "--dry-run"]  # fmt: skip
    done = cli(*args)
    assert done.returncode == 0, done.stderr
    assert (
        "moving (trajectory): 20 rounds of 400 ms, 9 link changes (5 gained, 4 lost)" in done.stdout
    )
    assert "links.json" in done.stdout and "--links" in done.stdout
    wrong = cli(*args[:-1], "--speed", "0.1")
    assert wrong.returncode == 2 and "--speed is for --motion waypoint" in wrong.stderr


@pytest.mark.parametrize("weights", [None, "weights/general-T4.l2w"])
def test_a_learned_model_runs_in_windows_of_t_restarted_on_the_graph_of_the_day(
    team: TeamFactory, weights: str | None
) -> None:
    """The test weights' T = 4, and a model that reads hop profiles (its ball restarts with
    h): --rounds 20 is five windows; windows 3 and 4 (rounds 12-19) lie after the last change
    (round 10), so their estimates are the same, bit for bit."""
    tl = world(ROUNDS)
    given = {} if weights is None else {"weights": REPO / weights}
    summary = (
        team(TEAM, rounds=ROUNDS, period_ms=PERIOD_MS, lockstep=True, **given)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .run()
    )
    assert summary.status == "ok", [w.message for w in summary.warnings]
    for rid, records in rounds_of(summary.to_dict()).items():
        assert [r["round"] for r in records] == list(range(ROUNDS)), rid
        assert [r["window"] for r in records] == [t // 4 for t in range(ROUNDS)]
        assert [r["partial"] for r in records] == [t % 4 < 3 for t in range(ROUNDS)]
        assert all(r["neighbors"] == neighbours(tl, rid, r["round"]) for r in records)
        est = [r["estimate"] for r in records]
        assert est[12:16] == est[16:20], rid
        assert est[8:12] != est[12:16], rid  # a different graph in window 2 (round 10 changes)


def test_a_learned_models_rounds_must_be_whole_windows(team: TeamFactory) -> None:
    moving = team(TEAM, rounds=6, period_ms=PERIOD_MS)
    moving.move(motion="trajectory", trajectory=TRAJECTORY)
    with pytest.raises(ValueError, match="--rounds 6 must be a multiple of the model's T = 4"):
        moving.plan()
    static = team(TEAM, rounds=8, period_ms=PERIOD_MS)
    with pytest.raises(ValueError, match="--rounds is for --estimator classical or flood"):
        static.plan()


@pytest.mark.parametrize(
    ("estimator", "duration_s", "rounds"),
    [("flood", 7.8, 20), ("flood", 8.0, 20), ("flood", 8.01, 21), ("gnn", 6.0, 16)],
)
def test_duration_s_is_the_worlds_time_in_rounds(
    team: TeamFactory, estimator: str, duration_s: float, rounds: int
) -> None:
    """S / period rounds rounded up (8.0 s of 400 ms rounds: 20); a GNN's (the test weights'
    T = 4) up to whole windows; the world plans every one of them."""
    given = {"weights": AUTO} if estimator == "flood" else {"agree_rounds": 0}
    plan = (
        team(TEAM, estimator=estimator, period_ms=PERIOD_MS, duration_s=duration_s, **given)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .plan()
    )
    assert plan.options.rounds == rounds and plan.steps == rounds
    assert plan.timeline is not None and plan.timeline.rounds == rounds
    assert all(c.rounds == rounds for c in plan.agents.values())


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"duration_s": 4.0, "rounds": 20}, "give --rounds N or --duration-s S, not both"),
        ({"duration_s": 0.0}, "--duration-s must be"),
        ({"duration_s": 1e6}, "--duration-s must be"),
    ],
)
def test_a_bad_duration_is_one_line(team: TeamFactory, options: dict, message: str) -> None:
    moving = team(TEAM, estimator="flood", weights=AUTO, period_ms=PERIOD_MS, **options)
    with pytest.raises(ValueError, match=message) as err:
        moving.move(motion="trajectory", trajectory=TRAJECTORY).plan()
    assert "\n" not in str(err.value)
    static = team(TEAM, estimator="flood", weights=AUTO, period_ms=PERIOD_MS, duration_s=4.0)
    with pytest.raises(ValueError, match="--duration-s is for a moving team"):
        static.plan()


def test_auto_runs_a_moving_team_with_the_general_model_of_short_windows(
    team: TeamFactory,
) -> None:
    plan = (
        team(TEAM, weights=AUTO, period_ms=PERIOD_MS, duration_s=8.0, agree_rounds=0)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .plan()
    )
    assert Path(plan.options.weights).name == "general-T4.l2w" and plan.steps == 20
    assert plan.weights_choice is not None and "a moving team" in plan.weights_choice
    assert "(local, T = 4), 20 rounds in windows of 4" in plan.model_text
    static = team(TEAM, weights=AUTO).plan()
    assert Path(static.options.weights).name != "general-T4.l2w"


@pytest.mark.slow
def test_a_moving_run_draws_its_tracking_and_snapshots_and_the_summary_names_them(
    team: TeamFactory,
) -> None:
    """The test weights (T = 4) in two windows: tracking.png and snapshots.png beside
    topology.png, named by summary.json; a static run draws neither."""
    pytest.importorskip("matplotlib")
    summary = (
        team(TEAM, rounds=8, period_ms=PERIOD_MS, lockstep=True)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .run()
    )
    assert summary.status == "ok", [w.message for w in summary.warnings]
    run_dir = Path(summary.run_dir)
    on_disk = json.loads((run_dir / "summary.json").read_text())
    for field, name in [("picture", "topology.png"), ("tracking_picture", "tracking.png"),
                        ("snapshots_picture", "snapshots.png")]:  # fmt: skip
        assert getattr(summary, field) == on_disk[field] == str(run_dir / name), field
        assert (run_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", name
    static = team(TEAM, estimator="flood", weights=AUTO, rounds=4).run()
    assert static.picture is not None and Path(static.picture).exists()
    assert static.tracking_picture is None and static.snapshots_picture is None
    assert not (Path(static.run_dir) / "tracking.png").exists()


def test_lockstep_rounds_run_off_the_clock_on_the_same_world(team: TeamFactory) -> None:
    """--lockstep: round r still is t = r x P for the world (the same links every round), but
    it begins when round r - 1 ends: 20 rounds of a 2 s period take far less than 40 s."""
    slow = 2000.0  # the world at P = 2 s (robot a's path is over by round 2; then it stands)
    topo = load_topology(TEAM)
    assert topo.range is not None
    paths = read_trajectory(TRAJECTORY, topo.ids)
    tl = timeline(paths, topo.ids, topo.range, slow / 1e3, ROUNDS)
    summary = (
        team(TEAM, estimator="flood", weights=AUTO, rounds=ROUNDS, period_ms=slow, lockstep=True)
        .move(motion="trajectory", trajectory=TRAJECTORY)
        .run()
    )
    assert summary.status == "ok", [w.message for w in summary.warnings]
    assert summary.timeline is not None
    assert summary.timeline.links == tuple(len(links) for links in tl.links)
    for rid, records in rounds_of(summary.to_dict()).items():
        assert [r["neighbors"] for r in records] == [neighbours(tl, rid, r) for r in range(ROUNDS)]
        span = records[-1]["time"] - records[0]["time"]
        assert span < (ROUNDS - 1) * slow / 1e3 / 4, (rid, span)  # on the clock: >= 38 s
    dry = team(TEAM, estimator="flood", weights=AUTO, rounds=4, period_ms=slow, lockstep=True)
    text = dry.move(motion="trajectory", trajectory=TRAJECTORY).plan().dry_run_text()
    assert "(lockstep: rounds off the clock)" in text


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"lockstep": True}, "--lockstep needs --period-ms P > 0"),
        ({"lockstep": True, "period_ms": 400.0, "netns": True}, "--lockstep does not take --netns"),
    ],
)
def test_lockstep_needs_a_period_and_no_netns(
    team: TeamFactory, options: dict, message: str
) -> None:
    with pytest.raises(ValueError, match=message) as err:
        team(TEAM, estimator="flood", weights=AUTO, rounds=4, **options).plan()
    assert "\n" not in str(err.value)
