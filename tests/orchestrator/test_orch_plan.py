"""One plan (orchestrator/plan.py): each input read once, frozen, the agents' command lines
written by one writer, and no import cycle inside orchestrator/ (issue 11)."""

from __future__ import annotations

import ast
import dataclasses
import sys
from pathlib import Path

import pytest

import agent.weights
from agent.config import AgentConfig, build_parser, parse_args
from orchestrator.__main__ import main
from orchestrator.faults import Delay, Drop, Kill, Stall
from orchestrator.generate import ring
from orchestrator.options import RunOptions
from orchestrator.plan import make_plan

REPO = Path(__file__).resolve().parents[2]


def _count_weight_loads(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Replace `load_weights` in every module that imported it; returns the calls seen."""
    calls: list[str] = []
    original = agent.weights.load_weights

    def counting(path, *args, **kwargs):  # type: ignore[no-untyped-def]
        calls.append(str(path))
        return original(path, *args, **kwargs)

    for module in list(sys.modules.values()):
        if getattr(module, "load_weights", None) is original:
            monkeypatch.setattr(module, "load_weights", counting)
    return calls


def test_dry_run_reads_the_weights_file_once(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, weights4: Path, capsys
) -> None:
    import orchestrator.envelope  # noqa: F401  (loaded, so its name is replaced too)
    import orchestrator.runner  # noqa: F401

    calls = _count_weight_loads(monkeypatch)
    topo, runs = str(REPO / "topologies/ring10.json"), str(tmp_path / "runs")
    argv = ["run", topo, "--weights", str(weights4), "--runs-dir", runs, "--dry-run"]
    rc = main([*argv, "--kill", "robot=3,round=1"])
    assert rc == 0, capsys.readouterr().err
    assert calls == [str(weights4.resolve())]
    assert "--exit-at-round 1" in capsys.readouterr().out
    assert not (tmp_path / "runs").exists()


def test_the_plan_is_frozen_and_complete(tmp_path: Path, weights4: Path) -> None:
    topo = ring(5)
    faults = (Kill("1", round=2), Delay("2", 30.0, from_round=1), Drop(0.5, link=("3", "4")))
    options = RunOptions(weights=weights4, runs_dir=tmp_path, seed=7, period_ms=5.0)
    plan = make_plan(topo, faults, options)
    with pytest.raises(dataclasses.FrozenInstanceError):
        plan.run_id = "other"  # type: ignore[misc]
    with pytest.raises(TypeError):
        plan.agents["1"] = AgentConfig()  # type: ignore[index]
    assert plan.steps == 4 and plan.faults == faults and len(plan.lines) == 3
    assert plan.agents["1"].exit_at_round == 2 and plan.agents["2"].delay_ms is not None
    assert {r.sender for r in plan.agents["3"].drop} == {"4"}
    assert all(plan.agents[r].seed == 7 and plan.agents[r].period_ms == 5.0 for r in topo.ids)
    # every robot's command line parses back into exactly its configuration
    endpoints = {rid: f"tcp/127.0.0.1:{7000 + k}" for k, rid in enumerate(topo.ids)}
    for rid in topo.ids:
        kw = {"endpoints": endpoints, "router": "tcp/127.0.0.1:6999", "log": tmp_path / "x"}
        argv = plan.agent_argv(rid, **kw)
        assert argv[:3] == list(options.agent_command)
        assert parse_args(argv[3:]) == plan.agent_config(rid, **kw)
    assert not any(tmp_path.iterdir())  # a plan writes nothing


def test_a_big_team_puts_its_progress_less_often(tmp_path: Path, weights4: Path) -> None:
    """Issue 15, point 4: the progress put is one message per robot per round that the rounds
    do not need; past 50 robots it goes every ceil(n / 50) rounds, unless told."""
    options = RunOptions(weights=weights4, runs_dir=tmp_path, insecure=True)
    assert make_plan(ring(50), (), options).agents["0"].progress_every == 1
    assert make_plan(ring(120), (), options).agents["0"].progress_every == 3
    told = dataclasses.replace(options, progress_every=0)
    assert make_plan(ring(120), (), told).agents["0"].progress_every == 0
    with pytest.raises(ValueError, match="--progress-every"):
        make_plan(ring(5), (), dataclasses.replace(options, progress_every=-1))


@pytest.mark.parametrize(
    ("options", "faults", "words"),
    [
        ({"round_timeout_ms": 0.0}, (), "--round-timeout-ms"),
        ({"run_id": "-x"}, (), "run id"),
        ({}, (Stall("1", 100.0, round=1), Stall("1", 100.0, time=0.5)), "two stalls"),
        ({}, (Kill("9", round=1),), "not in topology"),
        ({"weights": Path("missing.l2w")}, (), "missing.l2w"),
    ],
)
def test_make_plan_refuses_bad_input_in_one_line(
    tmp_path: Path, weights4: Path, options, faults, words: str
) -> None:
    opts = RunOptions(**{"weights": weights4, "runs_dir": tmp_path, **options})
    with pytest.raises(ValueError, match=words) as info:
        make_plan(ring(4), faults, opts)
    assert "\n" not in str(info.value) and not any(tmp_path.iterdir())


def test_an_existing_run_directory_is_refused_before_anything_starts(
    tmp_path: Path, weights4: Path
) -> None:
    (tmp_path / "taken").mkdir()
    with pytest.raises(ValueError, match="exists"):
        make_plan(ring(4), (), RunOptions(weights=weights4, runs_dir=tmp_path, run_id="taken"))


def test_every_agent_option_is_declared_once_and_argparse_is_built_from_it() -> None:
    flags = {a.dest for a in build_parser()._actions} - {"help", "robot_config"}
    assert flags == {f.name for f in dataclasses.fields(AgentConfig)}
    for f in dataclasses.fields(AgentConfig):
        assert f.metadata["help"] and "kind" in f.metadata, f.name


def test_no_import_cycle_inside_orchestrator() -> None:
    """Every import between orchestrator modules, TYPE_CHECKING ones included."""
    pkg = REPO / "orchestrator"
    graph: dict[str, set[str]] = {}
    for path in pkg.glob("*.py"):
        name = path.stem
        graph[name] = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                if node.module.startswith("orchestrator."):
                    graph[name].add(node.module.split(".")[1])
                elif node.module == "orchestrator":
                    graph[name].update(a.name for a in node.names)
            elif isinstance(node, ast.Import):
                for a in node.names:
                    if a.name.startswith("orchestrator."):
                        graph[name].add(a.name.split(".")[1])
    graph.pop("__init__", None)  # the package's re-exports
    for deps in graph.values():
        deps.discard("__init__")

    def visit(node: str, path: list[str]) -> None:
        if node in path:
            raise AssertionError("import cycle: " + " -> ".join([*path[path.index(node) :], node]))
        for dep in sorted(graph.get(node, ())):
            visit(dep, [*path, node])

    for node in sorted(graph):
        visit(node, [])
