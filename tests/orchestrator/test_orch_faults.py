"""The fault vocabulary (flags, scenario files), the plan it becomes, and the injector."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S, child_command

from agent.config import AgentConfig
from agent.faults import DelayRule, DropRule
from orchestrator.faults import (
    Delay,
    Drop,
    FaultError,
    Kill,
    Partition,
    Stall,
    count,
    fault_to_dict,
    load_scenario,
    make_fault,
    parse_flag,
)
from orchestrator.generate import line, ring
from orchestrator.inject import FaultSchedule as FaultPlan
from orchestrator.inject import Hooks, Injector
from orchestrator.procstate import is_frozen
from orchestrator.supervisor import Supervisor
from orchestrator.testing import poll_for

FLAGS = [
    ("kill", "robot=3,round=2", Kill("3", round=2)),
    ("kill", "robot=3,time=1.5s", Kill("3", time=1.5)),
    ("stall", "robot=3,round=2,ms=800ms", Stall("3", 800.0, round=2)),
    ("stall", "robot=a-1,time=0.5,ms=100", Stall("a-1", 100.0, time=0.5)),
    ("delay", "robot=3,ms=20", Delay("3", 20.0)),
    ("delay", "robot=3,ms=20,jitter=5,from=1,until=3", Delay("3", 20.0, 5.0, 1, 3)),
    ("drop", "robot=*,p=20%", Drop(0.2, robot="*")),
    (
        "drop",
        "link=3:4,p=0.5,from=1,until=3",
        Drop(0.5, link=("3", "4"), from_round=1, until_round=3),
    ),
    ("partition", "groups=0:1/2:3,from=2", Partition((("0", "1"), ("2", "3")), from_round=2)),
]


@pytest.mark.parametrize(("kind", "spec", "want"), FLAGS)
def test_flags_parse_and_round_trip_through_the_scenario_form(kind: str, spec: str, want) -> None:
    fault = parse_flag(kind, spec)
    assert fault == want
    d = fault_to_dict(fault)
    assert d["kind"] == kind
    assert make_fault(kind, {k: v for k, v in d.items() if k != "kind"}) == fault
    assert fault.describe()


@pytest.mark.parametrize(
    ("kind", "spec", "problem"),
    [
        ("kill", "robot=3", "exactly one of round=R or time"),
        ("kill", "robot=3,round=1,time=2", "exactly one of round=R or time"),
        ("kill", "robot=3,round=-1", "round number"),
        ("kill", "robot=3,round=1,speed=2", "unknown key 'speed'"),
        ("stall", "robot=3,round=1", "missing ms"),
        ("drop", "p=1.5,robot=2", "probability"),
        ("drop", "p=0.5", "exactly one of robot"),
        ("drop", "link=1,p=0.5", "two robot ids"),
        ("delay", "robot=1,ms=0", "positive"),
        ("partition", "groups=0:1,from=3,until=2", "must be after"),
        ("kill", "robot 3", "key=value"),
        ("boom", "robot=1", "unknown fault kind"),
        ("stall", "robot=3,round=1,ms=1e308", "too long: at most 3600000 ms"),
        ("delay", "robot=3,ms=1e308", "too long"),
        ("delay", "robot=3,ms=20,jitter=1e9", "too long"),
        ("kill", "robot=3,time=1e12", "too late: at most 86400 s"),
        ("link-delay", "link=1:2,ms=1e308", "too long"),
    ],
)
def test_bad_flags_say_what_is_wrong(kind: str, spec: str, problem: str) -> None:
    with pytest.raises(FaultError, match=problem) as err:
        parse_flag(kind, spec)
    assert "\n" not in str(err.value) and str(err.value).startswith(f"--{kind}")


def test_scenario_file_uses_the_same_vocabulary(tmp_path: Path) -> None:
    path = tmp_path / "s.json"
    path.write_text(
        json.dumps(
            {
                "name": "chaos",
                "period_ms": 20,
                "faults": [
                    {"kind": "kill", "robot": 3, "round": 2},
                    {"kind": "drop", "link": [1, 2], "p": "20%", "from": 1},
                    {"kind": "partition", "groups": [[0, 1], [2]], "until": 3},
                ],
            }
        )
    )
    sc = load_scenario(path)
    assert sc.period_ms == 20.0 and sc.name == "chaos"
    assert sc.faults == (
        Kill("3", round=2),
        Drop(0.2, link=("1", "2"), from_round=1),
        Partition((("0", "1"), ("2",)), until_round=3),
    )
    path.write_text(json.dumps({"faults": [{"kind": "kill", "robot": 1, "round": 1, "x": 0}]}))
    with pytest.raises(FaultError, match=r"s\.json: fault 0: kill: unknown key 'x'"):
        load_scenario(path)
    path.write_text(json.dumps({"faults": [], "speed": 1}))
    with pytest.raises(FaultError, match=r"unknown key\(s\) \['speed'\]"):
        load_scenario(path)


def test_plan_turns_faults_into_agent_hooks_on_the_right_ends() -> None:
    topo = ring(6)  # 0-1-2-3-4-5-0
    plan = FaultPlan(
        (
            Kill("1", round=2),
            Stall("2", 500.0, round=1),
            Delay("3", 25.0),
            Drop(0.2, link=("4", "5"), from_round=1, until_round=3),
            Partition((("0", "1", "2"),), from_round=2),
        ),
        topo,
        steps=4,
    )
    h = plan.hooks
    assert h["1"] == Hooks(exit_at_round=2)
    # without until a fault ends with the model rounds: until_round = T = 4
    assert h["0"] == Hooks(drop=(DropRule("5", 1.0, 2, 4),))
    assert h["2"].stop_at_round == 1
    assert h["3"] == Hooks(delay_ms=DelayRule(25.0, 0, 4), drop=(DropRule("2", 1.0, 2, 4),))
    # link 4-5 both ways, rounds 1..2: one half-open convention, the fault's own
    assert h["4"].drop[0] == DropRule("5", 0.2, 1, 3) and h["5"].drop[0] == DropRule("4", 0.2, 1, 3)
    # the cut of {0,1,2} | {3,4,5} on a ring: links 2-3 and 5-0, p = 1 from round 2
    assert h["2"].drop[-1] == DropRule("3", 1.0, 2, 4)
    assert DropRule("0", 1.0, 2, 4) in h["5"].drop
    assert plan.doomed() == {"1"} and len(plan.lines) == 5
    # the fault's rules, by fault: what its effect is credited from
    # (receiver, the index of the rule in its drop hooks)
    assert plan.drop_rules[3] == [("4", 0), ("5", 0)]
    cfg = h["3"].apply(AgentConfig(id="3", neighbors=("2", "4"), weights="w", run_id="r"))
    assert "--delay-ms" in cfg.to_argv() and cfg.drop == h["3"].drop


@pytest.mark.parametrize(
    ("fault", "problem"),
    [
        (Kill("9", round=1), "robot '9' is not in topology"),
        (Kill("1", round=4), "past the last round"),
        (Drop(0.5, link=("0", "2")), "no link 0-2"),
        (Partition((("0", "1"), ("1", "2"))), "in two groups"),
        (Partition((("0", "1", "2", "3"),)), "at least two groups"),
        (Delay("1", 10.0, from_round=4), "past the last round"),
    ],
)
def test_plan_rejects_faults_that_do_not_fit_the_team(fault, problem: str) -> None:
    with pytest.raises(FaultError, match=problem):
        FaultPlan((fault,), line(4), steps=4)


def test_injector_kills_and_stalls_on_time_and_resumes_a_self_stopped_child(
    tmp_path: Path,
) -> None:
    topo = line(3)
    plan = FaultPlan(
        (Kill("0", time=0.05), Stall("1", 150.0, time=0.05), Stall("2", 100.0, round=1)), topo, 4
    )
    sup = Supervisor()
    try:
        for rid in topo.ids:
            marker = tmp_path / f"{rid}.m"
            flags = ["--stop-self"] if rid == "2" else []
            sup.spawn(rid, child_command("misbehave", "--marker", str(marker), *flags))
            poll_for(marker.exists, WAIT_S, what=f"child {rid}")
        inj = Injector(plan, sup.children)
        t0 = time.monotonic()
        inj.start(t0)

        def step() -> bool:
            inj.tick()
            return not inj.pending

        poll_for(step, WAIT_S, interval=0.002, what="all faults to fire")
        assert sup.wait_all(WAIT_S, [sup["0"], sup["2"]])
        assert sup["0"].exit_signal == "SIGKILL" and sup["2"].returncode == 0
        assert (tmp_path / "2.m.resumed").exists() and not is_frozen(sup["1"].pid)
        events = [(e["robot"], e["event"]) for e in inj.fired]
        assert events.count(("1", "SIGCONT")) == 1 and ("0", "SIGKILL") in events
        assert ("2", "seen stopped") in events and ("2", "SIGCONT") in events
        by = {(e["robot"], e["event"]): e["time_s"] for e in inj.fired}
        assert by[("1", "SIGCONT")] - by[("1", "SIGSTOP")] >= 0.15
        assert by[("0", "SIGKILL")] >= 0.05
    finally:
        sup.stop_all()
        assert not sup.leftover()


def test_two_stalls_on_one_robot_are_refused_in_one_line() -> None:
    from orchestrator.faults import FaultError, Stall
    from orchestrator.generate import ring
    from orchestrator.inject import FaultSchedule as FaultPlan

    topo = ring(4)
    for a, b in (
        (Stall("1", 500.0, round=1), Stall("1", 500.0, time=0.2)),
        (Stall("1", 500.0, time=0.1), Stall("1", 900.0, time=0.3)),
    ):
        with pytest.raises(FaultError, match="two stalls") as info:
            FaultPlan((a, b), topo, 4)
        assert "\n" not in str(info.value)
    FaultPlan((Stall("1", 500.0, time=0.1), Stall("2", 500.0, time=0.1)), topo, 4)  # two robots


@pytest.mark.parametrize(
    "flags", [["--stall", "robot=3,round=1,ms=1e308"], ["--delay", "robot=3,ms=1e308"]]
)
def test_huge_holds_exit_2_in_one_line_and_spawn_nothing(tmp_path: Path, flags: list[str]) -> None:
    runs = tmp_path / "runs"
    res = subprocess.run(
        [sys.executable, "-m", "orchestrator", "run", "topologies/ring10.json"]
        + ["--runs-dir", str(runs), *flags],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=WAIT_S,
    )
    assert res.returncode == 2 and "too long" in res.stderr, res.stderr
    assert len(res.stderr.strip().splitlines()) == 1 and not runs.exists()


def test_timed_faults_fire_from_the_timer_thread_while_the_caller_is_busy(
    tmp_path: Path,
) -> None:
    """Nothing calls `tick`: the injector's own thread fires the kill and the stall (with
    its SIGCONT) while this thread computes, as the runner's spawning would."""
    topo = line(2)
    plan = FaultPlan((Kill("0", time=0.05), Stall("1", 100.0, time=0.05)), topo, 4)
    sup = Supervisor()
    inj = Injector(plan, sup.children)
    try:
        for rid in topo.ids:
            marker = tmp_path / f"{rid}.m"
            sup.spawn(rid, child_command("misbehave", "--marker", str(marker)))
            poll_for(marker.exists, WAIT_S, what=f"child {rid}")
        inj.start(time.monotonic())
        deadline, busy = time.monotonic() + WAIT_S, 0
        while inj.pending or sup["0"].poll() is None:  # busy: pure Python, no tick
            busy = (busy * 31 + 7) % 1_000_003
            assert time.monotonic() < deadline, "the timer thread did not fire"
        events = {e["event"]: e for e in inj.fired}
        assert {"SIGKILL", "SIGSTOP", "SIGCONT"} <= set(events)
        assert sup["0"].exit_signal == "SIGKILL"
        assert not is_frozen(sup["1"].pid)
        for e in events.values():  # the lag: when it acted less when it was due
            assert e["lag_s"] >= 0
        assert events["SIGCONT"]["time_s"] - events["SIGSTOP"]["time_s"] >= 0.1
    finally:
        inj.close()
        sup.stop_all()
        assert not sup.leftover()


def test_a_signal_that_reached_a_robot_already_done_is_not_fired() -> None:
    """A time kill that lands as its robot finishes (its final record says done, or its
    result is in: status done) changed nothing: reported as not fired, the signal named."""
    from orchestrator.results.assemble import _settled

    sent = {"fault": 0, "robot": "9", "event": "SIGKILL", "by": "orchestrator", "time_s": 0.09}
    robots = {"9": {"status": "done"}, "3": {"status": "killed"}}
    late = _settled(dict(sent), robots)
    assert (
        late["not_fired"]
        and late["signal"] == "SIGKILL"
        and late["event"].startswith("not fired: the robot had finished its rounds")
    )
    assert _settled({**sent, "robot": "3"}, robots) == {**sent, "robot": "3"}  # it fired
    for other in ("SIGSTOP", "SIGCONT"):  # a stalled robot resumes and finishes: done
        assert _settled({**sent, "event": other}, robots) == {**sent, "event": other}


def test_counts_read_as_english() -> None:
    assert count(1, "state") == "1 state" and count(0, "state") == "0 states"
    assert count(2, "receiving robot") == "2 receiving robots"
    plan = FaultPlan((Drop(0.5, link=("0", "1")),), line(3), 4)
    assert plan.lines == ["[0] drop states on link 0-1 (both ways) with p = 0.5 from round 0 "
                          "to the end: --drop on 2 receiving ends"]  # fmt: skip


def test_a_self_stopped_robot_is_seen_stopped_no_earlier_than_it_stopped() -> None:
    """Issue 25: the orchestrator "saw" a robot stopped before it stopped (the time of a
    pass, taken before the check). The clock is read after the check says frozen."""
    clock = [100.0]

    class Alive:
        running, pid = True, 1

        @property
        def frozen(self) -> bool:  # the robot stops while the injector looks
            clock[0] = 105.0
            return True

        def send(self, sig: object) -> bool:
            return True

    plan = FaultPlan((Stall("1", 100.0, round=1),), line(2), 4)
    inj = Injector(plan, {"1": Alive()}, clock=lambda: clock[0])  # type: ignore[dict-item]
    inj.start(100.0, thread=False)
    inj.tick()
    (seen,) = inj.fired
    assert seen["event"] == "seen stopped" and seen["time_s"] == 5.0
    clock[0] = 105.1
    inj.tick()
    assert inj.fired[-1]["event"] == "SIGCONT" and inj.fired[-1]["lag_s"] == 0.0
