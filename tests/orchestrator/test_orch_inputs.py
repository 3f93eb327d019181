"""The user's inputs: validate every file, shipped names from any folder, `make`, topology
version 2 (positions and a range), and the bad-input battery (one line, exit 2, nothing left)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S, cli

from agent.files import FileError, read_regular_file
from agent.security import MAX_CN, robot_cn
from orchestrator import credentials
from orchestrator.envelope import resolve_weights, shipped_weights
from orchestrator.formats import load_topology
from orchestrator.generate import SHAPES, make, random_geometric
from orchestrator.options import WEIGHTS_DIR
from orchestrator.testing import poll_for
from orchestrator.topology import (
    SHIPPED_DIR,
    Topology,
    TopologyError,
    _components,
    resolve_topology,
    shipped_topologies,
)


def one_error(res: subprocess.CompletedProcess[str], *words: str) -> str:
    """The run exited 2 with one error line holding every word; returns it."""
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2 and len(lines) == 1, (res.returncode, res.stderr)
    assert all(w in lines[0] for w in words), lines[0]
    return lines[0]


# -- validate: every file, one line each ---------------------------------------------------------


def test_validate_checks_every_file_and_reports_each(tmp_path: Path) -> None:
    make("ring", "5").write(tmp_path / "a.json")
    (tmp_path / "bad.json").write_text('{"robots": [1, 2], "links": [[1, 3]]}')
    make("line", "4").write(tmp_path / "c.json")
    res = cli("validate", "a.json", "bad.json", "c.json", cwd=tmp_path)
    assert res.returncode == 2
    assert res.stdout.splitlines() == [
        "ok a.json: ring5, 5 robots, 5 links, lambda_2 1.3820",
        "ok c.json: line4, 4 robots, 3 links, lambda_2 0.5858",
    ]
    one_error(res, "bad.json", "unknown robot '3'")
    assert cli("validate", "a.json", "c.json", cwd=tmp_path).returncode == 0


# -- shipped names from any folder ----------------------------------------------------------------


def test_shipped_names_resolve_from_a_folder_outside_the_checkout(tmp_path: Path) -> None:
    res = cli("validate", "rgg10", "ring10.json", cwd=tmp_path)
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[0] == "ok rgg10: rgg10, 10 robots, 20 links, lambda_2 0.5636"
    runs = tmp_path / "runs"
    dry = cli("run", "rgg10", "--weights", "global-T8", "--dry-run", cwd=tmp_path)
    assert dry.returncode == 0, dry.stderr
    assert f"weights {WEIGHTS_DIR / 'global-T8.l2w'} " in dry.stdout
    assert f"({SHIPPED_DIR / 'rgg10.json'})" in dry.stdout
    assert not runs.exists()  # a dry run writes nothing
    unknown = cli("validate", "rgg11", cwd=tmp_path)
    one_error(unknown, "rgg11", "not a shipped topology", ", ".join(shipped_topologies()))
    bad_w = cli("run", "rgg10", "--weights", "global-T9", "--dry-run", cwd=tmp_path)
    one_error(bad_w, "global-T9", "not a shipped model", "global-T8")
    # the README's checkout-relative paths, typed in another folder: the name to use instead
    path_t = cli("run", "topologies/rgg10.json", "--dry-run", cwd=tmp_path)
    one_error(path_t, "topologies/rgg10.json: no such file", "from any folder: rgg10)")
    path_w = cli("run", "rgg10", "--weights", "weights/local-T4.l2w", "--dry-run", cwd=tmp_path)
    one_error(path_w, "weights/local-T4.l2w: no such file", "--weights local-T4)")


def test_a_file_in_the_folder_or_a_path_wins_over_a_shipped_name(tmp_path: Path) -> None:
    (tmp_path / "rgg10").write_text("a b\n")  # an edge list named like a shipped team
    os.chdir(tmp_path)
    try:
        assert resolve_topology("rgg10") == Path("rgg10")
        assert load_topology("rgg10").ids == ("a", "b")
        assert resolve_topology("sub/my10.json") == Path("sub/my10.json")  # a path as given
        with pytest.raises(TopologyError, match=r"no such file .*named by itself.*: ring10\)"):
            resolve_topology("sub/ring10.json")  # a missing path that names a shipped team
        (tmp_path / "sub").mkdir()
        (tmp_path / "sub" / "ring10.json").write_text("x y\n")
        assert resolve_topology("sub/ring10.json") == Path("sub/ring10.json")  # it exists
        assert resolve_topology("ring10") == SHIPPED_DIR / "ring10.json"
        (tmp_path / "general").write_bytes(b"")
        assert resolve_weights("general") == Path("general")
    finally:
        os.chdir(REPO)
    with pytest.raises(TopologyError, match="cannot read"):
        load_topology(tmp_path / "nosuch" / "my10.json")
    with pytest.raises(TopologyError, match="named by itself"):
        load_topology(tmp_path / "nosuch" / "ring10.json")


def test_weights_names_with_or_without_the_suffix() -> None:
    assert "general" in shipped_weights() and "global-T8" in shipped_weights()
    assert resolve_weights("global-T8") == WEIGHTS_DIR / "global-T8.l2w"
    assert resolve_weights("global-T8.l2w") == WEIGHTS_DIR / "global-T8.l2w"
    assert resolve_weights("general") == WEIGHTS_DIR / "general.l2w"


# -- make, and topology version 2 (positions and a range) -----------------------------------------


@pytest.mark.parametrize(
    ("shape", "size", "robots", "links"),
    [
        ("grid", "3x4", 12, 17),
        ("line", "6", 6, 5),
        ("ring", "7", 7, 7),
        ("star", "5", 5, 4),
        ("platoon", "2x4", 8, 10),
        ("platoon", "3", 6, 7),
        ("tree", "9", 9, 8),
        ("random", "12", 12, None),
    ],
)
def test_make_writes_a_team_with_positions(
    tmp_path: Path, shape: str, size: str, robots: int, links: int | None
) -> None:
    out = tmp_path / "t.json"
    res = cli("make", shape, size, "--seed", "3", "-o", str(out))
    assert res.returncode == 0, res.stderr
    topo = load_topology(out)
    assert len(topo) == robots and all(r.pos is not None for r in topo.robots)
    assert links is None or len(topo.links) == links
    assert res.stderr.strip() == (
        f"wrote {out}: {robots} robots, {len(topo.links)} links, lambda_2 {topo.lambda2():.4f}"
    )
    stdout = cli("make", shape, size, "--seed", "3")
    assert stdout.stdout == out.read_text()  # the same seed, the same file


def test_make_random_is_orchestrator_random() -> None:
    a = cli("make", "random", "15", "--range", "0.4", "--seed", "3").stdout
    assert a == cli("random", "--robots", "15", "--range", "0.4", "--seed", "3").stdout
    assert a == random_geometric(15, 0.4, seed=3).to_json()
    assert make("tree", "9", seed=1) != make("tree", "9", seed=2)


@pytest.mark.parametrize(
    ("args", "problem"),
    [
        (("grid", "3"), "is not RxC"),
        (("ring", "2"), "at least 3 robots"),
        (("platoon", "3x4"), "2 rails"),
        (("line", "1"), "at least 2 robots"),
        (("star", "5000"), "over the limit of 1000"),
        (("line", "9" * 5000), "is not N"),
        (("random", "30", "--range", "0.01"), "raise --range"),
        (("random", "30", "--range", "nan"), "must be finite"),
        (("grid", "3x3", "--side", "2"), "--side: for make random"),
    ],
)
def test_make_refuses_bad_sizes_in_one_line(args: tuple[str, ...], problem: str) -> None:
    res = cli("make", *args)
    one_error(res, problem)
    assert res.stdout == ""
    assert set(SHAPES) == {"grid", "line", "ring", "star", "platoon", "tree", "random"}


def test_a_v2_file_with_a_range_gives_the_computed_links(tmp_path: Path) -> None:
    want = random_geometric(30, 0.3, seed=5)
    doc = {
        "format": "gnnl2-topology",
        "version": 2,
        "range": 0.3,
        "robots": [{"id": r.id, "pos": list(r.pos or ())} for r in want.robots],
    }
    path = tmp_path / "hand.json"
    path.write_text(json.dumps(doc))
    got = load_topology(path)
    assert {frozenset(lk) for lk in got.links} == {frozenset(lk) for lk in want.links}
    assert got.lambda2() == pytest.approx(want.lambda2())
    # a hand-written one: a unit square with one diagonal in range
    hand = {"version": 2, "range": 1.2, "robots": [
        {"id": "a", "pos": [0, 0]}, {"id": "b", "pos": [1, 0]},
        {"id": "c", "pos": [1, 1]}, {"id": "d", "pos": [0, 1]},
    ]}  # fmt: skip
    path.write_text(json.dumps(hand))
    assert set(load_topology(path).links) == {("a", "b"), ("a", "d"), ("b", "c"), ("c", "d")}
    hand["range"] = 1.5  # both diagonals (1.414) are in range
    path.write_text(json.dumps(hand))
    assert len(load_topology(path).links) == 6


def test_version_1_files_stay_valid_and_v2_is_written(tmp_path: Path) -> None:
    for name in shipped_topologies():  # the shipped files say version 1
        assert json.loads((SHIPPED_DIR / f"{name}.json").read_text())["version"] == 1
        load_topology(SHIPPED_DIR / f"{name}.json")
    assert json.loads(make("ring", "4").to_json())["version"] == 2


@pytest.mark.parametrize(
    ("doc", "problem"),
    [
        ({"version": 1, "range": 1.0, "robots": [{"id": "a", "pos": [0, 0]}]}, "needs version 2"),
        ({"range": 1.0, "robots": [{"id": "a", "pos": [0, 0]}, "b"]}, "robot 'b' has none"),
        ({"range": 0, "robots": []}, "'range' must be a finite number > 0"),
        ({"range": 1.0, "links": [], "robots": []}, "not both"),
        (
            {"range": 1, "robots": [{"id": "a", "pos": [0, 0]}, {"id": "b", "pos": [0, 0, 1]}]},
            "same dimension",
        ),
        ({"version": 3, "robots": [], "links": []}, "knows 1..2"),
    ],
)
def test_bad_range_files_are_one_line(tmp_path: Path, doc: dict, problem: str) -> None:
    path = tmp_path / "r.json"
    path.write_text(json.dumps(doc))
    with pytest.raises(TopologyError, match=problem) as err:
        load_topology(path)
    assert "\n" not in str(err.value) and str(path) in str(err.value)


# -- the bad-input battery -------------------------------------------------------------------------


def test_a_64_character_id_gets_a_certificate_name_that_fits(tmp_path: Path) -> None:
    long_a, long_b = "a" * 64, "a" * 63 + "b"
    assert robot_cn("7") == "robot-7" and robot_cn("x" * 58) == "robot-" + "x" * 58
    cns = {robot_cn(r) for r in (long_a, long_b, "a" * 59, "a" * 41)}
    assert len(cns) == 4 and all(len(cn) <= MAX_CN for cn in cns)
    creds = credentials.make(tmp_path / "credentials", [long_a, "0"])  # raised before
    from cryptography import x509
    from cryptography.x509.oid import NameOID

    cert = x509.load_pem_x509_certificate(creds.robot(long_a).cert.read_bytes())
    cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
    assert cn == robot_cn(long_a)


def test_the_components_walk_the_ids_a_fixed_number_of_times() -> None:
    class Counted(list):
        walks = 0

        def __iter__(self):  # type: ignore[no-untyped-def]
            Counted.walks += 1
            return super().__iter__()

    ids = Counted(str(i) for i in range(2000))  # lone robots: 2,000 components
    comps = _components(ids, [("0", "1")])
    assert len(comps) == 1999 and comps[0] == ["0", "1"]
    assert Counted.walks <= 3  # a walk per component is time quadratic in their number


def test_100000_lone_ids_are_refused_before_the_team_is_built(tmp_path: Path) -> None:
    path = tmp_path / "lone.txt"
    path.write_text("".join(f"r{i}\n" for i in range(100_000)))
    res = cli("validate", str(path))
    one_error(res, "100000 robots is over the limit of 1000")
    with pytest.raises(TopologyError, match="disconnected"):  # linear: a quick answer
        Topology.build([str(i) for i in range(50_000)], [])


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ('{"name": "\\ud800x", "robots": [0, 1], "links": [[0, 1]]}', "lone surrogate"),
        ('{"robots": [' + "9" * 5000 + ', 1], "links": []}', "a number Python cannot read"),
        ('{"robots": [0, 1], "links": [[0, 1]], "meta": {"x": "\\udfff"}}', "lone surrogate"),
        ("[" * 100_000 + "]" * 100_000, "nested deeper than 64 levels"),
    ],
)
def test_unreadable_json_is_one_line(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "t.json"
    path.write_text(text)
    one_error(cli("validate", str(path)), str(path), problem)


def test_a_deep_scenario_is_one_line(tmp_path: Path) -> None:
    deep = tmp_path / "deep.json"
    deep.write_text('{"faults": ' + "[" * 100_000 + "]" * 100_000 + "}")
    res = cli("run", "ring10", "--scenario", str(deep), "--dry-run")
    one_error(res, str(deep), "nested deeper than 64 levels")


@pytest.mark.slow
def test_fifos_and_devices_are_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    runs = tmp_path / "runs"
    common = ("--runs-dir", str(runs), "--dry-run")
    for args, who in [
        (("run", "ring10", "--weights", str(fifo), *common), str(fifo)),
        (("run", "ring10", "--weights", "/dev/zero", *common), "/dev/zero"),
        (("run", "ring10", "--scenario", str(fifo), *common), str(fifo)),
        (("validate", str(fifo)), str(fifo)),
    ]:
        one_error(cli(*args, timeout=WAIT_S), who, "not a regular file")
    assert not runs.exists()
    big = tmp_path / "big"
    big.write_bytes(b"x" * 101)
    with pytest.raises(FileError, match="101 bytes is over the limit of 100"):
        read_regular_file(big, 100)
    assert read_regular_file(big, 101) == b"x" * 101


def _owned_by(pid_of: str, creds_root: Path, keep: bool = False) -> None:
    """Make credentials under ``creds_root`` in a child process that then exits."""
    code = (
        "import sys; from orchestrator import credentials; "
        f"credentials.make(sys.argv[1], ['0', '1'], keep={keep})"
    )
    subprocess.run([sys.executable, "-c", code, str(creds_root)], check=True, timeout=WAIT_S)


@pytest.mark.slow
def test_sweep_removes_the_keys_of_runs_whose_orchestrator_is_gone(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    _owned_by("dead", runs / "dead" / "credentials")
    _owned_by("kept", runs / "kept" / "credentials", keep=True)
    live = credentials.make(runs / "live" / "credentials", ["0"])  # this process: alive
    dead = credentials.RunCredentials(runs / "dead" / "credentials")
    assert len(dead.keys()) == 3
    res = cli("cleanup", "--runs-dir", str(runs))
    assert res.returncode == 0, res.stderr
    assert res.stdout.splitlines()[0] == (
        "removed 3 private key(s) of 1 run(s) whose orchestrator is gone: dead"
    )
    assert dead.keys() == [] and dead.ca.exists()  # the certificates stay
    assert len(credentials.RunCredentials(runs / "kept" / "credentials").keys()) == 3
    assert len(live.keys()) == 2
    _owned_by("dead2", runs / "dead2" / "credentials")  # the next run sweeps too
    from orchestrator.rundir import RunDir

    RunDir.create(runs, "next")
    assert credentials.RunCredentials(runs / "dead2" / "credentials").keys() == []


def test_a_run_killed_mid_spawn_leaves_no_key_after_cleanup(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    proc = subprocess.Popen(
        [sys.executable, "-m", "orchestrator", "run", "rgg10", "--runs-dir", str(runs),
         "--run-id", "killed", "--period-ms", "200", "--no-picture"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    creds = credentials.RunCredentials(runs / "killed" / "credentials")
    try:
        poll_for(
            lambda: len(creds.keys()) >= 11 or proc.poll() is not None, WAIT_S, 0.02, "the keys"
        )
        assert len(creds.keys()) == 11  # the orchestrator's and the ten robots'
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=WAIT_S)
    assert len(creds.keys()) == 11  # SIGKILL: nothing deleted them
    res = cli("cleanup", "--runs-dir", str(runs))
    assert res.returncode == 0 and "removed 11 private key(s) of 1 run(s)" in res.stdout
    assert creds.keys() == []


def test_a_tls_run_of_64_character_ids_runs(tmp_path: Path, weights4: Path) -> None:
    ids = ["a" * 64, "a" * 63 + "b", "c"]  # two long ids alike in their first 41 characters
    path = tmp_path / "long.json"
    path.write_text(json.dumps({"robots": ids, "links": [[ids[0], ids[1]], [ids[1], ids[2]]]}))
    runs = tmp_path / "runs"
    res = cli(
        "run", str(path), "--weights", str(weights4), "--runs-dir", str(runs), "--run-id", "long",
        "--ready-timeout-s", str(WAIT_S), "--no-picture", "--json",
    )  # fmt: skip
    assert res.returncode == 0, res.stderr[-2000:]
    summary = json.loads(res.stdout)
    assert summary["security"]["tls"] is True and summary["security"]["acl"] is True
    assert credentials.RunCredentials(runs / "long" / "credentials").keys() == []
