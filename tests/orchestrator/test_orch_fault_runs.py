"""Faults on real agent processes, written with the `team` fixture as a user would."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
import zenoh
from conftest import WAIT_S
from test_orch_team import assert_matches_reference

from agent import keys, wire
from agent.inputs import uniform
from orchestrator.generate import line, ring
from orchestrator.results.report import read_log
from orchestrator.testing import TeamFactory, poll_for


def rounds(log: str) -> list[dict]:
    return [r for r in read_log(Path(log)) if r["type"] == "round"]


def test_kill_one_mid_run_the_others_finish_and_the_report_names_it(team: TeamFactory) -> None:
    topo = ring(8)
    summary = team(topo, picture=False).kill(3, at_round=2).run()
    assert summary.ok and summary.lost == ["3"]
    assert summary.robot(3)["status"] == "killed" and summary.robot(3)["exit_signal"] == "SIGKILL"
    for rid in topo.ids:
        if rid != "3":
            r = summary.robot(rid)
            assert r["status"] == "done" and r["rounds_completed"] == 4, rid
    assert summary.robot(2)["dead_neighbors"] == ["3"]
    surv = summary["surviving"]
    assert surv["lambda2"] == pytest.approx(topo.without(["3"]).lambda2()) and surv["connected"]
    # the killed robot's log is valid JSON lines up to its last record
    lines = Path(summary.robot(3)["log"]).read_text().splitlines()
    assert len(read_log(Path(summary.robot(3)["log"]))) == len(lines)


def test_kill_at_a_time_is_a_real_sigkill_from_the_orchestrator(team: TeamFactory) -> None:
    summary = team(line(6), picture=False).period(300).kill(4, at_time=0.15).run()
    assert summary.ok and summary.lost == ["4"]
    fired = summary["faults"][0]["fired"]
    assert fired[0]["event"] == "SIGKILL" and fired[0]["time_s"] >= 0.15
    # its lag, when it went less when it was due, in the event and the fault's entry
    assert fired[0]["lag_s"] == pytest.approx(fired[0]["time_s"] - 0.15, abs=1e-5)
    assert summary["faults"][0]["lag_s"] == fired[0]["lag_s"]
    assert summary.robot(4)["rounds_completed"] < 4


@pytest.mark.slow
def test_stall_longer_than_the_lease_the_others_do_not_wait(team: TeamFactory) -> None:
    stall_ms = 3000.0  # the lease is 1 s
    summary = (
        team(ring(6), picture=False, round_timeout_ms=1500).stall(2, stall_ms, at_round=1).run()
    )
    assert summary.ok, summary.statuses()
    fired = {e["event"]: e["time_s"] for e in summary["faults"][0]["fired"]}
    assert fired["SIGCONT"] - fired["seen stopped"] >= stall_ms / 1000
    resumed_at = fired["SIGCONT"]
    start = min(r["time"] for r in read_log(Path(summary.robot(0)["log"])) if r["type"] == "go")
    for rid in ("0", "1", "3", "4", "5"):
        r = summary.robot(rid)
        assert r["status"] == "done" and r["rounds_completed"] == 4
        last = rounds(r["log"])[-1]
        assert last["time"] - start < resumed_at, f"robot {rid} waited for the stalled one"
    assert "2" in summary.robot(1)["dead_neighbors"] + [
        n for rec in rounds(summary.robot(1)["log"]) for n in rec["late"]
    ]


def test_delay_holds_one_robots_states_and_changes_no_estimate(
    team: TeamFactory, weights4: Path
) -> None:
    topo = ring(6)
    summary = team(topo, picture=False).delay(3, ms=60, jitter=5, from_round=1).run()
    assert summary.ok
    assert_matches_reference(summary, topo, weights4)
    waits = [rec["duration_ms"] for rec in rounds(summary.robot(2)["log"])]
    assert sum(waits) >= 50  # robot 2 waits for robot 3's delayed states (rounds pipeline)
    event = summary["faults"][0]["fired"][0]["event"]
    assert event == "agent started with --delay-ms 60.0:1:4 --delay-jitter-ms 5"


def test_drop_20_percent_completes_and_counts_the_drops(team: TeamFactory) -> None:
    summary = team(ring(8), picture=False, seed=5).drop(0.2).run()
    assert summary.ok and summary.lost == []
    assert all(r["rounds_completed"] == 4 for r in summary.robots.values())
    injected = summary["dropped"]["injected"]
    assert 0 < injected < 64
    assert injected == sum(r["dropped"].get("injected", 0) for r in summary.robots.values())


def test_partition_into_two_halves_both_finish(team: TeamFactory) -> None:
    topo = ring(8)  # halves 0..3 and 4..7: the cut is links 3-4 and 7-0
    summary = team(topo, picture=False).partition([[0, 1, 2, 3], [4, 5, 6, 7]], from_round=1).run()
    assert summary.ok and all(r["rounds_completed"] == 4 for r in summary.robots.values())
    for a, b in (("3", "4"), ("4", "3"), ("0", "7"), ("7", "0")):
        recs = rounds(summary.robot(a)["log"])
        assert all(b not in rec["heard"] for rec in recs[1:]), (a, b)
    assert summary["dropped"]["injected"] > 0


def test_two_teams_at_once_do_not_hear_each_other(team: TeamFactory, weights4: Path) -> None:
    a_topo, b_topo = ring(6), line(6)  # same robot ids, different graphs
    a, b = team(a_topo, picture=False), team(b_topo, picture=False)
    with a.start() as run_a, b.start() as run_b:
        assert run_a.wait_ready() and run_b.wait_ready()
        run_a.start()
        run_b.start()
        sa, sb = run_a.wait(), run_b.wait()
    assert sa.ok and sb.ok and sa["run_id"] != sb["run_id"]
    for s, topo in ((sa, a_topo), (sb, b_topo)):
        assert_matches_reference(s, topo, weights4)
        for rid, r in s.robots.items():
            # no foreign, forged or not_neighbor message reached anyone
            assert not r["dropped"], (rid, r["dropped"])
            assert all(set(rec["heard"]) <= set(topo.neighbors(rid)) for rec in rounds(r["log"]))


def junk_messages(run_id: str, hidden: int) -> list[tuple[str, bytes]]:
    """(key, payload) pairs no robot may accept: junk, malformed, forged, foreign."""
    h = np.full(hidden, 7.0)

    def state(sender: str, rnd: int, vec: np.ndarray, run: str = run_id) -> bytes:
        return wire.encode(wire.State(run, sender, rnd, vec))

    nan = msgpack.packb(
        {
            "v": wire.WIRE_VERSION,
            "type": "state",
            "run": run_id,
            "from": "1",
            "round": 1,
            "h": np.full(hidden, np.nan).tobytes(),
        },
        use_bin_type=True,
    )
    return [
        (keys.state(run_id, "1"), os.urandom(64)),  # junk
        (keys.state(run_id, "1"), b"\x00" * (wire.MAX_MESSAGE_BYTES + 1)),  # oversized
        (keys.state(run_id, "1"), state("1", 1, np.ones(hidden + 3))),  # wrong dimension
        (keys.state(run_id, "1"), nan),  # NaN-carrying
        (keys.state(run_id, "3"), state("1", 1, h)),  # forged: sender is not the key's robot
        (keys.state(run_id, "9"), state("9", 1, h)),  # not a neighbour of anyone
        (keys.state(run_id, "1"), state("1", 1, h, run="other-run")),  # foreign run
        (keys.progress(run_id, "1"), b"junk"),  # junk on the orchestrator's keys too
        (keys.result(run_id, "1"), os.urandom(32)),
    ]


def test_junk_and_forged_messages_during_a_run_leave_estimates_unchanged(
    team: TeamFactory, weights4: Path
) -> None:
    """The agents' own defences (the wire decoder, the inbox): --insecure, so that junk can
    reach them at all (with TLS and the ACL it cannot: tests/orchestrator/test_orch_security.py)."""
    topo = ring(6)
    hidden = load_hidden(weights4)
    with team(topo, picture=False, insecure=True).period(400).start() as run:
        assert run.wait_ready()
        # an attacker peer on robot 2's radio link, besides the orchestrator's own session
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", f'["{run.endpoints["2"]}"]')
        conf.insert_json5("scouting/multicast/enabled", "false")
        with zenoh.open(conf) as attacker:
            run.start()
            batch = junk_messages(run.run_id, hidden)
            deadline = time.monotonic() + WAIT_S
            # until the last round is reported, or every robot has exited (a lost progress
            # put must not keep the flood going after the run)
            while (
                run.sup.running() and min(run.control.snapshot().progress.values(), default=-1) < 3
            ):
                for key, payload in batch:
                    run.control.session.put(key, payload)
                    attacker.put(key, payload)
                assert time.monotonic() < deadline, "the run did not reach its last round"
                time.sleep(0.02)  # pace the flood; the loop ends on a condition
            summary = run.wait()
    assert summary.ok
    assert_matches_reference(summary, topo, weights4)
    dropped = summary["dropped"]
    for reason in ("malformed", "oversized", "dimension", "nonfinite", "forged", "not_neighbor"):
        assert dropped.get(reason, 0) > 0, (reason, dropped)
    assert run.control is not None


def load_hidden(weights: Path) -> int:
    from agent.weights import load_weights

    return load_weights(weights).config.hidden_size


def test_the_fixture_stops_what_a_test_left_running(tmp_path: Path, weights4: Path) -> None:
    factory = TeamFactory(tmp_path, weights=weights4, ready_timeout_s=WAIT_S)
    run = factory(ring(4), picture=False).start()
    poll_for(lambda: len(run.sup.running()) == 4, WAIT_S, what="agents to spawn")
    assert all(pid for pid, _ in factory.pids())
    assert factory.close() == []  # close() stops them: nothing is left
    assert run.summary is not None and run.summary.status == "not-ready"


def test_the_same_seed_drops_the_same_states_and_gives_the_same_estimates(
    team: TeamFactory,
) -> None:
    """Drop coins are hashes of (seed, receiver, sender, round), not draws in arrival order.

    A dropped state did arrive, so its receiver does not wait for it: with rounds off the
    clock (no period) and a long round timeout, the run depends on the coins alone, however
    loaded the machine (at a 600 ms period a stalled host made states late)."""
    runs = [
        team(ring(6), picture=False, round_timeout_ms=10000, seed=seed).drop(0.3).run()
        for seed in (3, 3, 4)
    ]
    first, again, other = runs
    assert first.ok and again.ok and other.ok

    def dropped(s) -> dict:
        out = {}
        for rid, r in s.robots.items():
            for rec in rounds(r["log"]):
                out[(rid, rec["round"])] = tuple(sorted(rec["missing"]))
        return out

    assert dropped(first) == dropped(again) and first["dropped"] == again["dropped"]
    assert {r: v["estimate"] for r, v in first.robots.items()} == {
        r: v["estimate"] for r, v in again.robots.items()
    }
    assert first["dropped"]["injected"] > 0 and dropped(other) != dropped(first)


def test_each_drop_fault_is_credited_with_its_own_drops(team: TeamFactory) -> None:
    """Issue 11: `--drop robot=1,p=1 --drop robot=5,p=1,from=2` reported the sum for both."""
    topo = ring(8)
    summary = (
        team(topo, picture=False, period_ms=300)
        .drop(1.0, robot=1)
        .drop(1.0, robot=5, from_round=2)
        .run()
    )
    assert summary.ok
    first, second = (f["fired"][-1] for f in summary["faults"])
    # robot 1 drops both neighbours' states in all 4 rounds; robot 5 in rounds 2 and 3
    assert first["dropped"] == 8 and first["robot"] == "1"
    assert second["dropped"] == 4 and second["robot"] == "5"
    assert summary["dropped"]["injected"] == 12


def test_overlapping_drop_faults_are_each_credited_by_their_own_p(team: TeamFactory) -> None:
    """Issue 25: `--drop robot=*,p=0.6 --drop robot=*,p=0.1` credited all drops to both. The
    rules share one coin u per state; each drop counts for every fault whose p exceeds u,
    as the receiver's log says (``injected``: [sender, round, rules])."""
    topo, seed = ring(10), 11
    summary = team(topo, picture=False, seed=seed).drop(0.6).drop(0.1).run()
    assert summary.ok
    total = summary["dropped"]["injected"]
    wide, narrow = (f["fired"][-1] for f in summary["faults"])
    by_coin = {0: 0, 1: 0}
    for rid, r in summary.robots.items():
        for rec in rounds(r["log"]):
            for sender, rnd, rules in rec.get("injected", []):
                u = uniform("l2gnn-drop", seed, rid, sender, rnd)
                # a ring robot's rules: fault 0's on its 2 neighbours, then fault 1's
                assert [i // 2 for i in rules] == [k for k, p in ((0, 0.6), (1, 0.1)) if u < p]
                for i in rules:
                    by_coin[i // 2] += 1
    assert wide["dropped"] == total == by_coin[0] > 0
    assert narrow["dropped"] == by_coin[1] < total
    assert narrow["event"].startswith(f"{by_coin[1]} state")


def test_a_time_fault_after_its_robot_finished_is_reported_as_not_fired(team: TeamFactory) -> None:
    summary = team(line(3), picture=False).kill(1, at_time=30.0).run()
    fired = summary["faults"][0]["fired"]
    assert summary.robot(1)["status"] == "done" and summary.robot(1)["exit_signal"] is None
    assert len(fired) == 1 and fired[0]["not_fired"] and "not fired" in fired[0]["event"]


def test_a_kill_that_reaches_a_robot_already_done_is_reported_not_fired(
    team: TeamFactory,
) -> None:
    """Issue 25: a time kill landing as its robot finished was reported as a fired SIGKILL
    while the robot was `done`. Made deterministic: the zygote is held stopped, so robot 1,
    done and exited, stays a zombie the orchestrator still counts as running; then the
    kill falls due (the injector's clock is moved on) and the SIGKILL goes to it."""
    run = team(line(3), picture=False).kill(1, at_time=3600.0).start()
    offset = [0.0]
    run.injector.clock = lambda: time.monotonic() + offset[0]
    zygote = run.sup.zygote.pid
    try:
        assert run.wait_ready()
        os.kill(zygote, signal.SIGSTOP)  # nothing reaps the robots now
        run.start()
        pid = run.sup["1"].pid
        log = run.dir.robot_log("1")

        def done_and_gone() -> bool:
            final = [r for r in read_log(log) if r["type"] == "final"] if log.exists() else []
            return bool(final) and final[0]["status"] == "done" and _state(pid) == "Z"

        poll_for(done_and_gone, WAIT_S, what="robot 1 done and exited")
        offset[0] = 7200.0  # the kill is due
        poll_for(lambda: run.injector.fired, WAIT_S, what="the kill to be sent")
        assert run.injector.fired[0]["event"] == "SIGKILL"  # sent: the pid was still there
    finally:
        os.kill(zygote, signal.SIGCONT)
    summary = run.wait()
    assert summary.robot(1)["status"] == "done" and summary.ok
    (event,) = summary["faults"][0]["fired"]
    assert event["not_fired"] and event["signal"] == "SIGKILL"
    assert event["event"].startswith("not fired: the robot had finished its rounds")


def _state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "?"
