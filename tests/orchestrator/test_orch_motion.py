"""Moving teams without robots: range files with a loss curve, disconnected range files (a
warning), generators that write positions and a range, and the ``orchestrator motion``
preview end to end."""

from __future__ import annotations

import csv
import json
import warnings
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import cli

from agent.radio import LossCurve
from orchestrator.__main__ import main
from orchestrator.formats import load_topology
from orchestrator.generate import grid, make, random_geometric, with_range
from orchestrator.options import RunOptions
from orchestrator.plan import make_plan
from orchestrator.topology import Robot, Topology, TopologyError, TopologyWarning

SPLIT = {  # two pairs 1 apart, out of range 0.5 of each other
    "version": 2,
    "range": 0.5,
    "robots": [{"id": "a", "pos": [0, 0]}, {"id": "b", "pos": [0.3, 0]},
               {"id": "c", "pos": [1.3, 0]}, {"id": "d", "pos": [1.6, 0]}],
}  # fmt: skip


def write(path: Path, doc: dict) -> Path:
    path.write_text(json.dumps(doc))
    return path


def test_a_range_file_with_a_loss_curve_round_trips(tmp_path: Path) -> None:
    base = random_geometric(12, 0.45, seed=2)
    curve = LossCurve(start=0.25, max=0.9)
    topo = Topology.from_range(base.robots, 0.45, curve, name="lossy", meta={"m": 1})
    doc = json.loads(topo.to_json())
    assert doc["range"] == 0.45 and doc["loss"] == curve.to_dict() and "links" not in doc
    back = load_topology(topo.write(tmp_path / "lossy.json"))
    assert replace(back, source=topo.source) == topo  # robots, links, range, loss, name
    assert back.loss == curve and back.links == base.links
    listed = json.loads(json.dumps(topo.to_dict(listed=True)))  # the run directory's form
    assert "range" not in listed and "loss" not in listed
    assert load_topology(write(tmp_path / "l.json", listed)).links == topo.links


LOSS = {"model": "smoothstep"}


@pytest.mark.parametrize(
    ("doc", "problem"),
    [
        ({"version": 1, "range": 1.0, "loss": LOSS}, "'range' needs version 2"),
        ({"version": 1, "links": [["a", "b"]], "loss": LOSS}, "'loss' needs version 2"),
        ({"links": [["a", "b"]], "loss": LOSS}, "'loss' needs a 'range'"),
        ({"range": 1.0, "loss": {**LOSS, "start": 2}}, "'start' must be a number in"),
        ({"range": 1.0, "loss": {"model": "cliff"}}, "loss model 'cliff' is not known"),
    ],
)
def test_a_bad_loss_curve_is_one_line_naming_the_file(
    tmp_path: Path, doc: dict, problem: str
) -> None:
    path = write(tmp_path / "bad.json", {**doc, "robots": SPLIT["robots"]})
    with pytest.raises(TopologyError, match=problem) as err:
        load_topology(path)
    assert str(err.value).startswith(str(path)) and "\n" not in str(err.value)


def test_old_files_still_load_as_they_did(tmp_path: Path) -> None:
    v1 = {"version": 1, "robots": ["a", "b", "c"], "links": [["a", "b"], ["b", "c"]]}
    topo = load_topology(write(tmp_path / "v1.json", v1))
    assert topo.range is None and topo.loss is None and len(topo.links) == 2
    assert json.loads(topo.to_json())["links"] == [["a", "b"], ["b", "c"]]
    for name in ("rgg10", "ring10", "grid3x3"):
        assert load_topology(name).range is None


def test_a_disconnected_range_file_warns_and_a_disconnected_list_is_an_error(
    tmp_path: Path,
) -> None:
    path = write(tmp_path / "split.json", SPLIT)
    with pytest.warns(TopologyWarning, match="disconnected \\(2 components") as caught:
        topo = load_topology(path)
    assert str(caught[0].message).startswith(str(path))
    assert topo.lambda2() == 0.0 and topo.links == (("a", "b"), ("c", "d"))
    listed = {"robots": ["a", "b", "c", "d"], "links": [["a", "b"], ["c", "d"]]}
    with pytest.raises(TopologyError, match="disconnected"):
        load_topology(write(tmp_path / "listed.json", listed))
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a connected range file warns of nothing
        load_topology(write(tmp_path / "ok.json", {**SPLIT, "range": 1.1}))


@pytest.mark.slow
def test_validate_prints_the_warning_and_run_refuses_it(tmp_path: Path) -> None:
    path = write(tmp_path / "split.json", SPLIT)
    res = cli("validate", str(path))
    assert res.returncode == 0 and res.stdout.startswith(f"ok {path}: split, 4 robots")
    assert res.stderr.startswith("orchestrator: warning: ") and res.stderr.count("\n") == 1
    res = cli("run", str(path), "--dry-run", "--estimator", "flood")
    assert res.returncode == 2 and "a run needs a connected team" in res.stderr.splitlines()[-1]
    lossy = Topology.from_range(grid(2, 2).robots, 1.2, LossCurve(), source="lossy.json")
    with pytest.raises(TopologyError, match="does not apply a 'loss' curve"):
        make_plan(lossy)
    connected = random_geometric(6, 0.6, seed=1)  # a connected range team runs as it stands
    assert make_plan(connected, options=RunOptions(estimator="flood")).topology == connected


@pytest.mark.slow
def test_generators_write_positions_and_a_range(tmp_path: Path) -> None:
    doc = json.loads(cli("random", "--robots", "15", "--range", "0.4", "--seed", "3").stdout)
    assert doc["range"] == 0.4 and "links" not in doc and len(doc["robots"]) == 15
    ranged = make("grid", "3x3", radius=1.2)
    assert ranged.range == 1.2 and set(ranged.links) == set(grid(3, 3).links)
    assert len(make("grid", "3x3", radius=1.5).links) == 12 + 8  # and the diagonals
    out = tmp_path / "ring.json"
    res = cli("make", "ring", "10", "--range", "0.7", "-o", str(out))
    assert res.returncode == 0, res.stderr
    ring = load_topology(out)
    assert ring.range == 0.7 and len(ring.links) == 10 and "links" not in out.read_text()
    with pytest.raises(TopologyError, match="leaves the team disconnected"):
        with_range(grid(3, 3), 0.9)
    res = cli("make", "line", "5", "--range", "0.5")
    assert res.returncode == 2 and "raise --range" in res.stderr and res.stdout == ""


@pytest.mark.slow
def test_the_preview_prints_the_changes_and_writes_its_files(tmp_path: Path) -> None:
    team = random_geometric(10, 0.4, seed=1).write(tmp_path / "team.json")
    args = ["motion", str(team), "--motion", "waypoint", "--speed", "0.1", "--pause-s", "0.5",
            "--period-ms", "250", "--rounds", "40", "--seed", "2"]  # fmt: skip
    res = cli(*args, "--out", str(tmp_path / "a"))
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0] == "rgg10: waypoint motion, 40 rounds of 250 ms (t = 0 to 9.75 s), " \
        "10 robots, range 0.4"  # fmt: skip
    assert lines[1].startswith("link changes: ") and lines[2].startswith("disconnected: ")
    assert lines[3].startswith("true lambda_2: min ")
    with (tmp_path / "a" / "timeline.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert [int(r["round"]) for r in rows] == list(range(40))
    assert float(rows[3]["t_s"]) == 0.75
    changes = sum(int(r["gained"]) + int(r["lost"]) for r in rows)
    assert lines[1].startswith(f"link changes: {changes} (") and changes > 0
    assert float(rows[0]["lambda2"]) == pytest.approx(load_topology(team).lambda2(), abs=1e-5)
    assert (tmp_path / "a" / "timeline.png").stat().st_size > 1000
    assert (tmp_path / "a" / "snapshots.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "snapshots.png" in lines[-1]
    # the positions it wrote are a trajectory file that replays the same timeline
    replay = cli("motion", str(team), "--motion", "trajectory", "--trajectory",
                 str(tmp_path / "a" / "positions.csv"), "--period-ms", "250", "--rounds", "40",
                 "--out", str(tmp_path / "b"))  # fmt: skip
    assert replay.returncode == 0, replay.stderr
    assert replay.stdout.splitlines()[1:4] == lines[1:4]
    same = (tmp_path / "b" / "timeline.csv").read_text()
    assert same == (tmp_path / "a" / "timeline.csv").read_text()
    again = cli(*args)  # the same seed, the same report
    assert again.stdout.splitlines()[:4] == lines[:4]


@pytest.mark.parametrize(
    ("args", "problem"),
    [
        (["--motion", "rigid", "--speed", "1"], "--speed is for --motion waypoint"),
        (["--velocity", "1,0"], "--velocity needs a --motion"),
        (["--motion", "waypoint", "--arena", "0,0,1"], "an arena is 4 numbers"),
        (["--motion", "waypoint", "--arena", "5,5,6,6"], "outside the arena"),
        (["--motion", "waypoint", "--period-ms", "0"], "--period-ms must be > 0"),
        (["--motion", "waypoint", "--rounds", "0"], "--rounds must be an integer in 1.."),
        (["--motion", "trajectory", "--trajectory", "nope.csv"], "cannot read the trajectory"),
        ([], "give --motion waypoint, rigid or trajectory"),
    ],
)
def test_bad_preview_input_is_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], problem: str
) -> None:
    team = random_geometric(6, 0.6, seed=1).write(tmp_path / "team.json")
    assert main(["motion", str(team), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and problem in err, err


def test_the_preview_needs_a_range_and_its_help_names_every_flag(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["motion", "ring10", "--motion", "rigid"]) == 2
    assert "no 'range'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["motion", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    flags = ("--motion {waypoint,rigid,trajectory}", "--speed V", "--pause-s S",
             "--arena X0,Y0,X1,Y1", "--velocity VX,VY", "--turn-rate RAD_S", "--trajectory FILE",
             "--period-ms MS", "--rounds N", "--seed", "--out DIR")  # fmt: skip
    for flag in flags:
        assert flag in text, flag
    assert "(default: 0.05)" in text and "(default: 500.0)" in text


def test_a_ranged_robot_list_is_checked_like_a_file() -> None:
    with pytest.raises(TopologyError, match="robot 'b' has none"):
        Topology.from_range([Robot("a", (0.0, 0.0)), Robot("b")], 1.0)
