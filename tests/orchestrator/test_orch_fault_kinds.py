"""A fault kind is declared once (orchestrator/faults.py): its flag and help, the scenario
file, the plan, summary.json and the Python API all come from that one class."""

from __future__ import annotations

import dataclasses
import json
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import pytest
from conftest import REPO

from orchestrator import Team, faults
from orchestrator.__main__ import main
from orchestrator.faults import (
    KINDS,
    FaultSpec,
    count,
    fault_to_dict,
    key,
    load_scenario,
    make_fault,
    parse_flag,
    robot_id,
    round_number,
)
from orchestrator.generate import ring
from orchestrator.inject import FaultSchedule

DOCS = (REPO / "docs" / "orchestrator.md").read_text(encoding="utf-8")


@dataclass(frozen=True)
class Deafen(FaultSpec):
    """Robot ``robot`` hears nothing from round ``from`` on (a toy kind of these tests)."""

    kind: ClassVar[str] = "deafen"
    usage: ClassVar[str] = "robot=ID[,from=R]"
    help: ClassVar[str] = "drop every state the robot receives"
    example: ClassVar[str] = "robot=1,from=2"
    robot: str = key(robot_id, "the deaf robot")
    from_round: int = key(round_number, "the first round it hears nothing", 0, name="from")

    def describe(self) -> str:
        return f"deafen robot {self.robot} from round {self.from_round}"

    def check(self, sched: Any) -> None:
        sched.check_robot(self.robot, self.kind)
        sched.check_round(self.from_round, self.kind)

    def apply(self, sched: Any, k: int) -> str:
        ends = sched.topology.neighbors(self.robot)
        for n in ends:
            sched.drop(k, self.robot, n, 1.0, self.from_round, None)
        return f"toy: --drop p=1 on {count(len(ends), 'input')} of robot {self.robot}"

    def credit(self, acc: Any) -> list[dict[str, Any]]:
        return [{**acc.drops(), "toy": True}]


@pytest.fixture
def deafen() -> Iterator[type[Deafen]]:
    faults.register(Deafen)
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield Deafen
    finally:
        faults.unregister("deafen")
        for s, h in handlers.items():  # cmd_run installs its own
            signal.signal(s, h)


def _run_help(capsys: pytest.CaptureFixture[str]) -> str:
    with pytest.raises(SystemExit):
        main(["run", "--help"])
    return " ".join(capsys.readouterr().out.split())  # argparse wraps lines


def test_a_kind_registered_in_one_place_reaches_help_dry_run_summary_and_api(
    deafen: type[Deafen], team: Any, tmp_path: Path, weights4: Path, capsys: Any
) -> None:
    assert "--deafen K=V,... robot=ID[,from=R]: drop every state the robot receives" in (
        _run_help(capsys)
    )
    topo = tmp_path / "ring4.json"
    ring(4).write(topo)
    base = ["run", str(topo), "--weights", str(weights4), "--runs-dir", str(tmp_path / "cli")]
    assert main([*base, "--deafen", "robot=1,from=2", "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "[0] deafen robot 1 from round 2: toy: --drop p=1 on 2 inputs of robot 1" in out
    assert main([*base, "--deafen", "robot=9", "--dry-run"]) == 2  # its own check
    assert "deafen: robot '9' is not in topology" in capsys.readouterr().err
    # the scenario file
    sc = tmp_path / "sc.json"
    sc.write_text(json.dumps({"faults": [{"kind": "deafen", "robot": 1, "from": 2}]}))
    assert load_scenario(sc).faults == (Deafen("1", 2),)
    # the Python API, run for real: summary.json credits the kind with its own drops
    made = team(ring(4), picture=False).deafen(1, from_round=2)
    assert made.faults == [Deafen("1", 2)] and "the deaf robot" in made.deafen.__doc__
    summary = made.run()
    assert summary.ok
    on_disk = json.loads(Path(summary.path).read_text())
    for s in (summary, on_disk):
        (entry,) = s["faults"]
        assert entry["kind"] == "deafen" and entry["fault"] == {
            "kind": "deafen",
            "robot": "1",
            "from": 2,
        }
        (credit,) = entry["fired"]
        # robot 1's two neighbours in rounds 2 and 3 (T = 4)
        assert credit["toy"] and credit["dropped"] == 4 and credit["robot"] == "1"
        assert credit["event"] == "4 states dropped at 1 receiving robot"


def test_an_unregistered_kind_is_gone_from_every_door(capsys: Any) -> None:
    assert "deafen" not in KINDS and "--deafen" not in _run_help(capsys)
    with pytest.raises(faults.FaultError, match="unknown fault kind 'deafen'"):
        make_fault("deafen", {"robot": 1})
    with pytest.raises(AttributeError):
        Team(ring(4)).deafen(1)  # type: ignore[attr-defined]


@pytest.mark.parametrize("kind", sorted(KINDS))
def test_every_kind_has_its_flag_docs_scenario_plan_and_api(kind: str, capsys: Any) -> None:
    cls = KINDS[kind]
    fault = parse_flag(kind, cls.example)
    entry = fault_to_dict(fault)
    items = {k: v for k, v in entry.items() if k != "kind"}
    assert entry["kind"] == kind and make_fault(kind, items) == fault
    assert f"--{kind} K=V,... {cls.usage}: {cls.help}" in _run_help(capsys)
    assert f"--{kind}" in DOCS, f"docs/orchestrator.md does not document --{kind}"
    # the API: a method per kind, taking the same keys (by field name) and documenting each
    by_field = {f.name: getattr(fault, f.name) for f in dataclasses.fields(fault)}
    made = getattr(Team(ring(4)), cls.api)(**by_field)
    assert made.faults == [fault]
    doc = getattr(Team(ring(4)), cls.api).__doc__
    assert all(f.metadata["help"] in doc for f in dataclasses.fields(fault))
    # the plan: its own line, with the mechanism
    plan = FaultSchedule((fault,), ring(4), steps=4)
    assert plan.lines == [
        f"[0] {fault.describe()}: {fault.apply(FaultSchedule((), ring(4), 4), 0)}"
    ]


def test_the_api_checks_values_as_the_flags_do() -> None:
    with pytest.raises(faults.FaultError, match="probability"):
        Team(ring(4)).drop(1.5)
    with pytest.raises(TypeError, match="unexpected keyword 'speed'"):
        Team(ring(4)).kill(1, speed=3)
    assert Team(ring(4)).drop(0.2).faults == [parse_flag("drop", "robot=*,p=0.2")]
    assert Team(ring(4)).kill(1, at_time=0.5).faults == [parse_flag("kill", "robot=1,time=0.5")]


def test_what_a_fault_still_cuts_at_the_end_is_its_own() -> None:
    """The scoring groups robots by the links still cut when the run ends (trust.py)."""
    topo = ring(4)
    every = {frozenset(x) for x in topo.links}
    assert parse_flag("link-down", "link=1:0").cut_at_end(topo) == {frozenset(("0", "1"))}
    assert parse_flag("link-down", "link=*").cut_at_end(topo) == every
    assert parse_flag("link-down", "link=0:1,from_s=0,until_s=1").cut_at_end(topo) == set()
    halves = parse_flag("partition", "groups=0:1,from=1")  # 2 and 3: one more group
    assert halves.cut_at_end(topo) == {frozenset(("1", "2")), frozenset(("3", "0"))}
    assert parse_flag("partition", "groups=0:1,until=3").cut_at_end(topo) == set()
    assert parse_flag("drop", "robot=*,p=1").cut_at_end(topo) == set()
