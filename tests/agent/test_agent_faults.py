"""Faults from the robot's side, with real agent processes: hooks, signals, junk on the wire."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

import msgpack
import numpy as np
import pytest
from agent_harness import AgentHarness, Router, poll_for, torch_estimates

from agent import keys, wire
from agent.faults import DropRule, drop_predicate
from agent.inputs import uniform
from agent.model import NumpyGNN
from agent.weights import load_weights

LINE = [(0, 1), (1, 2)]
PAIR = [(0, 1)]
SLOW_OK = ["--ready-timeout-s", "120"]
NO_AGREE = ["--agree-rounds", "0"]  # the model rounds alone


def _rounds(records: list[dict]) -> list[dict]:
    return [r for r in records if r["type"] == "round"]


def _proc_state(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return "?"


def test_exit_at_round_dies_and_neighbours_drop_it_at_once(
    team: AgentHarness, make_weights
) -> None:
    common = ["--autostart", "--round-timeout-ms", "60000", *SLOW_OK, *NO_AGREE]
    team.spawn_graph(3, LINE, make_weights(6), common, extra={1: ["--exit-at-round", "2"]})
    codes = team.wait_all()
    assert codes == {"r0": 0, "r1": -signal.SIGKILL, "r2": 0}
    dead = team.robots["r1"].records()  # read_log checks every line is complete JSON
    assert dead[-1]["type"] == "fault" and dead[-1]["fault"] == "exit" and dead[-1]["round"] == 2
    assert [r["round"] for r in _rounds(dead)] == [0, 1]
    assert not any(r["type"] == "final" for r in dead)
    for rid in ("r0", "r2"):
        robot = team.robots[rid]
        rounds = _rounds(robot.records())
        assert rounds[0]["heard"] == ["r1"]
        # r1 put its round-1 state just before it died: like any crash, it may not have left
        assert rounds[1]["heard"] == ["r1"] or rounds[1]["dead"] == ["r1"]
        for r in rounds[2:]:
            assert r["dead"] == ["r1"] and r["heard"] == []
        assert all(r["late"] == [] for r in rounds)
        # the deadline is 60 s: dropping r1 must not have waited for it
        assert all(r["duration_ms"] < 30000 for r in rounds)
        assert robot.final()["status"] == "done" and robot.final()["rounds_completed"] == 6


def test_stop_at_round_stalls_until_sigcont_and_is_late(team: AgentHarness, make_weights) -> None:
    # a lease of 3 s keeps the stalled robot alive (late, not dead) past the 300 ms deadline
    common = ["--autostart", "--round-timeout-ms", "300", "--lease-ms", "3000", *SLOW_OK]
    common += NO_AGREE
    team.spawn_graph(3, LINE, make_weights(6), common, extra={1: ["--stop-at-round", "1"]})
    stalled = team.robots["r1"]
    poll_for(lambda: stalled.has("fault", fault="stop"), what="the stop record")
    poll_for(lambda: _proc_state(stalled.proc.pid) == "T", what="r1 to be stopped")
    # both neighbours must have timed out their round 1 before r1 resumes (on a loaded
    # machine r2 can still be waiting in round 1 when r0 is done with it)
    neighbours = [team.robots["r0"], team.robots["r2"]]
    poll_for(
        lambda: all(r.has("round", round=1) for r in neighbours), what="r0, r2 to pass round 1"
    )
    assert stalled.has("round", round=1) is None
    os.kill(stalled.proc.pid, signal.SIGCONT)
    assert team.wait_all() == {"r0": 0, "r1": 0, "r2": 0}
    resume = stalled.has("fault", fault="resume")
    assert resume is not None and resume["round"] == 1 and resume["stalled_ms"] > 0
    assert stalled.final()["status"] == "done" and stalled.final()["rounds_completed"] == 6
    for rid in ("r0", "r2"):
        assert team.robots[rid].has("round", round=1)["late"] == ["r1"]


QUAD = [(0, 1), (1, 2), (2, 3)]  # a line of four: r0 - r1 - r2 - r3


def _agreement(robot) -> tuple[float | None, int]:
    final = robot.final()
    return final["agreed"], final["agreed_over"]


def _readout(robot, model: NumpyGNN) -> float:
    """The readout the robot flooded: from its final state h(T), or (a robot killed during the
    agreement has no final record) its last model round's estimate (linear test models)."""
    final = robot.has("final")
    if final is not None:
        return float(model.readout_local(np.asarray(final["state"])))
    last = [r for r in robot.records() if r["type"] == "round"][-1]
    return float(last["estimate"])


def test_a_robot_killed_in_the_agreement_leaves_the_others_agreeing(
    team: AgentHarness, make_weights
):
    """r3 dies at the start of the first agreement round (T = 2): its readout never leaves
    it, so the survivors agree, exactly, on the mean of their own three readouts."""
    weights = make_weights(2, seed=4)
    common = ["--autostart", "--round-timeout-ms", "60000", *SLOW_OK]
    team.spawn_graph(4, QUAD, weights, common, extra={3: ["--exit-at-round", "2"]})
    codes = team.wait_all()
    assert codes == {"r0": 0, "r1": 0, "r2": 0, "r3": -signal.SIGKILL}
    model = NumpyGNN(load_weights(weights))
    # (each survivor's own readout: under load r3's last model-round state can be lost in
    # its SIGKILL, which changes r2's readout, as any crash would)
    mine = [_readout(team.robots[r], model) for r in ("r0", "r1", "r2")]
    want = float(model.to_estimate(np.mean(mine)))
    got = {_agreement(team.robots[r]) for r in ("r0", "r1", "r2")}
    assert len(got) == 1  # the same bits on every survivor
    agreed, over = got.pop()
    assert over == 3 and abs(agreed - want) <= 1e-5
    assert any(r["dead"] == ["r3"] for r in team.robots["r2"].records() if r["type"] == "agree")


def test_a_robot_killed_after_flooding_its_readout_still_counts(team: AgentHarness, make_weights):
    """r3 dies at the second agreement round, after putting its readout in the first: where
    r2 heard it (almost always), the survivors agree on the mean of all four; where the put
    was lost in the SIGKILL (as any crash may lose its last put), on the other three."""
    weights = make_weights(2, seed=4)
    common = ["--autostart", "--round-timeout-ms", "60000", *SLOW_OK]
    team.spawn_graph(4, QUAD, weights, common, extra={3: ["--exit-at-round", "3"]})
    assert team.wait_all()["r3"] == -signal.SIGKILL
    model = NumpyGNN(load_weights(weights))
    readouts = [_readout(team.robots[f"r{i}"], model) for i in range(4)]
    np.testing.assert_allclose(readouts, torch_estimates(weights, 4, QUAD), atol=1e-5)
    first = team.robots["r2"].has("agree", round=2)
    assert first is not None
    counted = 4 if "r3" in first["heard"] else 3
    want = float(model.to_estimate(np.mean(readouts[:counted])))
    got = {_agreement(team.robots[r]) for r in ("r0", "r1", "r2")}
    assert len(got) == 1
    agreed, over = got.pop()
    assert over == counted and abs(agreed - want) <= 1e-5


def test_a_late_robot_in_the_agreement_delays_it_without_splitting_it(
    team: AgentHarness, make_weights
) -> None:
    """r1 stalls 1.5 s in the first agreement round (deadline 300 ms, lease 3 s: late, not
    dead). Its neighbours keep going (a round with a late neighbour is never the quiet one
    that ends the agreement), r1 catches up from its buffer, and all four agree exactly."""
    weights = make_weights(2, seed=4)
    common = ["--autostart", "--round-timeout-ms", "300", "--lease-ms", "3000", *SLOW_OK]
    team.spawn_graph(4, QUAD, weights, common, extra={1: ["--stop-at-round", "2"]})
    stalled = team.robots["r1"]
    poll_for(lambda: _proc_state(stalled.proc.pid) == "T", what="r1 to be stopped")
    poll_for(
        lambda: any(
            r["late"] == ["r1"] for r in team.robots["r0"].records() if r["type"] == "agree"
        ),
        what="r0 to find r1 late",
    )
    os.kill(stalled.proc.pid, signal.SIGCONT)
    assert team.wait_all() == {f"r{i}": 0 for i in range(4)}
    model = NumpyGNN(load_weights(weights))
    # each robot's own readout (with a 300 ms deadline, a loaded machine can make a model
    # round late too, so they need not equal the fault-free model's)
    readouts = [_readout(team.robots[f"r{i}"], model) for i in range(4)]
    want = float(model.to_estimate(np.mean(readouts)))
    got = {_agreement(team.robots[f"r{i}"]) for i in range(4)}
    assert len(got) == 1
    agreed, over = got.pop()
    assert over == 4 and abs(agreed - want) <= 1e-5


@pytest.mark.slow
def test_a_frozen_neighbour_does_not_hold_the_exit(
    team: AgentHarness, router: Router, make_weights
):
    """r0 dials r1; r1 freezes; zenoh's re-dial to it would hold r0's session close forever."""
    ring = [(0, 1), (1, 2), (2, 3), (0, 3)]
    common = ["--round-timeout-ms", "300", *SLOW_OK]
    team.spawn_graph(
        4, ring, make_weights(8), common, {1: ["--stop-at-round", "1"]}, router.endpoint
    )
    ids = [f"r{i}" for i in range(4)]
    poll_for(lambda: router.all_ready(ids), what="every robot's ready token")
    router.start()
    frozen, others = team.robots["r1"], [team.robots[r] for r in ("r0", "r2", "r3")]
    exited: dict[str, float] = {}

    def all_exited() -> bool:
        for r in others:
            if r.id not in exited and r.proc.poll() is not None:
                exited[r.id] = time.time()
        return len(exited) == len(others)

    poll_for(all_exited, what="the three others to exit while r1 is frozen")
    assert _proc_state(frozen.proc.pid) == "T", "r1 should still be stopped"
    for r in others:
        final = r.final()
        assert r.proc.returncode == 0 and final["status"] == "done", r.id
        # the session close is bounded (2 s); unbounded, zenoh holds it ~10 s (open_timeout)
        assert exited[r.id] - final["time"] < 7.0, (r.id, exited[r.id] - final["time"])
    os.kill(frozen.proc.pid, signal.SIGCONT)
    assert frozen.wait_exit() == 0 and frozen.final()["status"] == "done"


def test_delayed_states_slow_the_rounds_but_not_the_result(
    team: AgentHarness, make_weights
) -> None:
    weights = make_weights(4, seed=5)
    common = ["--autostart", "--round-timeout-ms", "60000", *SLOW_OK]
    team.spawn_graph(3, LINE, weights, common, extra={1: ["--delay-ms", "250"]})
    assert team.wait_all() == {"r0": 0, "r1": 0, "r2": 0}
    expected = torch_estimates(weights, 3, LINE)
    for i in range(3):
        final = team.robots[f"r{i}"].final()
        assert abs(final["estimate"] - expected[i]) <= 1e-5
    recs = team.robots["r0"].records()
    assert all(r["heard"] == ["r1"] and r["late"] == [] for r in _rounds(recs))
    # r1 starts round t+1 before its delayed h(t) leaves, so two rounds take one delay
    go = next(r for r in recs if r["type"] == "go")
    assert recs[-1]["time"] - go["time"] >= 2 * 0.25 - 0.05


def test_drop_hook_discards_states_in_its_rounds(team: AgentHarness, make_weights) -> None:
    """--drop SENDER:P:FROM:UNTIL, half-open: rounds 1 and 2. A dropped state is missing but
    not late: it arrived, so the robot does not wait the round out for it."""
    common = ["--autostart", "--round-timeout-ms", "300", *SLOW_OK]
    team.spawn_graph(3, LINE, make_weights(4), common, extra={1: ["--drop", "r0:1:1:3"]})
    assert team.wait_all() == {"r0": 0, "r1": 0, "r2": 0}
    rounds = _rounds(team.robots["r1"].records())
    for r in rounds:
        if r["round"] in (1, 2):
            assert r["heard"] == ["r2"] and r["missing"] == ["r0"] and r["late"] == []
        else:
            assert r["heard"] == ["r0", "r2"]
    # a round's record counts the drops made while it ran: r0's h(1) may arrive in round 0
    assert sum(r["dropped"].get("injected", 0) for r in rounds) == 2
    assert team.robots["r1"].final()["dropped"] == {"injected": 2}
    # each drop names the rules that dropped it: [sender, round, [rule indices]]
    injected = sorted(e for r in rounds for e in r.get("injected", []))
    assert injected == [["r0", 1, [0]], ["r0", 2, [0]]]


def test_overlapping_drop_rules_share_one_coin_and_each_names_itself() -> None:
    """Rules on one sender draw one coin u per state (old seeds keep their drops): a state
    is dropped by every rule with p > u, so a p = 0.1 rule drops a subset of a p = 0.6
    rule's, about a sixth (agent/faults.py drop_predicate)."""
    rules = (DropRule("a", 0.6), DropRule("a", 0.1), DropRule("b", 1.0, 0, 2))
    drop = drop_predicate(rules, 7, "me")
    assert drop is not None and drop_predicate((), 7, "me") is None
    both = only_first = 0
    for rnd in range(600):
        u = uniform("l2gnn-drop", 7, "me", "a", rnd)
        assert drop("a", rnd) == tuple(i for i, p in ((0, 0.6), (1, 0.1)) if u < p)
        both += drop("a", rnd) == (0, 1)
        only_first += drop("a", rnd) == (0,)
    assert drop("b", 1) == (2,) and drop("b", 2) == () and drop("c", 0) == ()
    assert 0.1 < both / (both + only_first) < 0.25  # 600 coins: 1/6 +- a few sigma


@pytest.mark.parametrize(("sig", "code"), [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_signal_while_waiting_for_start_leaves_complete_log(
    team: AgentHarness, make_weights, sig, code
):
    team.spawn_graph(2, PAIR, make_weights(2), SLOW_OK)  # no --autostart: waits for start
    robot = team.robots["r0"]
    poll_for(lambda: robot.has("ready"), what="r0 ready")
    os.kill(robot.proc.pid, sig)
    assert robot.wait_exit(60) == code
    final = robot.final()
    assert final["status"] == "terminated" and final["rounds_completed"] == 0
    assert [r["type"] for r in robot.records()] == ["start", "joined", "ready", "final"]


@pytest.mark.slow
def test_sigterm_mid_run_and_sigkill_mid_run(team: AgentHarness, make_weights) -> None:
    common = ["--autostart", "--period-ms", "400", *SLOW_OK]
    team.spawn_graph(3, LINE, make_weights(8), common)
    r0, r2 = team.robots["r0"], team.robots["r2"]
    poll_for(lambda: r0.has("round", round=1) and r2.has("round", round=1), what="round 1")
    os.kill(r0.proc.pid, signal.SIGTERM)
    os.kill(r2.proc.pid, signal.SIGKILL)
    assert r0.wait_exit(60) == 143 and r2.wait_exit(60) == -signal.SIGKILL
    final = r0.final()
    assert final["status"] == "terminated" and 2 <= final["rounds_completed"] < 8
    assert final["estimate"] is None
    killed = r2.records()  # valid JSON lines up to the last record
    assert killed and not any(r["type"] == "final" for r in killed)
    survivor = team.robots["r1"]
    assert survivor.wait_exit() == 0 and survivor.final()["status"] == "done"
    assert _rounds(survivor.records())[-1]["dead"] == ["r0", "r2"]


def test_fixed_period_paces_rounds(team: AgentHarness, make_weights) -> None:
    team.spawn_graph(2, PAIR, make_weights(4), ["--autostart", "--period-ms", "300", *SLOW_OK])
    assert team.wait_all() == {"r0": 0, "r1": 0}
    recs = team.robots["r0"].records()
    go = next(r for r in recs if r["type"] == "go")
    for r in _rounds(recs):
        assert r["time"] - go["time"] >= 0.3 * r["round"] - 0.005


@pytest.mark.slow
def test_junk_and_forged_messages_are_dropped_and_counted(
    team: AgentHarness, router: Router, make_weights
):
    weights = make_weights(4, seed=9)
    common = ["--period-ms", "700", "--round-timeout-ms", "60000", *SLOW_OK]
    team.spawn_graph(2, PAIR, weights, common, router=router.endpoint)
    poll_for(lambda: router.all_ready(["r0", "r1"]), what="both ready")
    run, hidden = team.run_id, 100
    h0 = NumpyGNN(load_weights(weights)).initial_state(1.0)  # r1's true state for round 0

    def state(**over: object) -> bytes:
        body: dict[str, object] = {
            "v": wire.WIRE_VERSION,
            "type": "state",
            "run": run,
            "from": "r1",
            "round": 3,
        }
        body["h"] = np.zeros(hidden).tobytes()
        body.update(over)
        return msgpack.packb(body, use_bin_type=True)

    key_r1 = keys.state(run, "r1")
    router.put(key_r1, b"\x93junk")  # malformed
    router.put(key_r1, b"\x00" * (wire.MAX_MESSAGE_BYTES + 10))  # oversized
    router.put(key_r1, state(v=7))  # version
    router.put(key_r1, state(run="another-team"))  # foreign
    router.put(keys.state(run, "r9"), state())  # forged: from r1 on r9's key
    router.put(keys.state(run, "r9"), state(**{"from": "r9"}))  # not a neighbour
    router.put(key_r1, state(h=np.zeros(hidden - 1).tobytes()))  # dimension
    router.put(key_r1, state(h=np.full(hidden, np.nan).tobytes()))  # nonfinite
    router.put(key_r1, state(round=99))  # bad round
    router.put(key_r1, wire.encode(wire.State(run, "r1", 0, h0)))  # the same as r1's: duplicate
    router.start()
    poll_for(lambda: team.robots["r0"].has("round", round=1), what="r0 past round 1")
    router.put(key_r1, wire.encode(wire.State(run, "r1", 0, h0)))  # stale
    assert team.wait_all() == {"r0": 0, "r1": 0}
    dropped = team.robots["r0"].final()["dropped"]
    for reason in ("malformed", "oversized", "version", "foreign", "forged", "not_neighbor"):
        assert dropped.get(reason) == 1, (reason, dropped)
    for reason in ("dimension", "nonfinite", "bad_round", "duplicate", "stale"):
        assert dropped.get(reason) == 1, (reason, dropped)
    expected = torch_estimates(weights, 2, PAIR)
    for i in range(2):
        assert abs(team.robots[f"r{i}"].final()["estimate"] - expected[i]) <= 1e-5


@pytest.mark.slow
def test_router_does_not_relay_between_unlinked_neighbours(
    team: AgentHarness, router: Router, make_weights
):
    """Two neighbours that only dial the router never see each other: nothing goes through it."""
    weights = str(make_weights(2))
    for rid, other in (("r0", "r1"), ("r1", "r0")):
        args = ["--neighbors", other, "--weights", weights, "-l", "tcp/127.0.0.1:0"]
        team.spawn(rid, [*args, "-e", router.endpoint, "--ready-timeout-s", "5"])
    poll_for(
        lambda: (
            router.has_token(keys.alive(team.run_id, "r0"))
            and router.has_token(keys.alive(team.run_id, "r1"))
        ),
        what="both alive at the router",
    )
    assert team.wait_all() == {"r0": 3, "r1": 3}
    for rid, robot in team.robots.items():
        assert robot.final()["status"] == "not_ready"
        # the final record names whose token it never saw
        assert robot.final()["unseen"] == ["r1" if rid == "r0" else "r0"]
