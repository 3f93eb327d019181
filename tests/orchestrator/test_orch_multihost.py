"""One command for a team over several hosts (issue 26, points 3 and 4): ``orchestrator run
--hosts FILE`` starts a worker per host (orchestrator/worker.py) through the host's launch
command, and each worker forks its robots on the orchestrator's request over the router.

The hosts of the end-to-end runs are network namespaces of this test's own
(orchestrator/netns/lab.py: one per host, each with its own address on one bridge, and one
for the orchestrator), many robots in each; every one is removed, also on failure. The
loopback runs need no root: hosts whose launch is ``[]`` (this machine) at 127.0.0.1.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from conftest import REPO, WAIT_S, cli
from test_orch_shutdown import pids_with

from orchestrator.generate import random_geometric, ring
from orchestrator.netns import network as netns
from orchestrator.netns.lab import Lab
from orchestrator.team import Team
from orchestrator.topology import Topology

WHY = netns.unavailable()
needs_netns = pytest.mark.skipif(WHY is not None, reason=f"no network namespaces here: {WHY}")
WEIGHTS = str(REPO / "weights/local-T4.l2w")
COMMON = ["--weights", WEIGHTS, "--json", "--no-picture", "--no-progress", "--seed", "5",
          "--round-timeout-ms", "10000", "--agree-rounds", "10"]  # fmt: skip


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _write(path: Path, data: Any) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def _loopback_hosts(tmp_path: Path, n: int, launch: list[str] | None = None) -> dict:
    """``n`` hosts on this machine (launch ``[]``), all at 127.0.0.1."""
    (tmp_path / "hostdirs").mkdir(exist_ok=True)
    hosts = [
        {"name": f"h{k}", "address": "127.0.0.1", "launch": [], "python": sys.executable,
         "dir": str(tmp_path / "hostdirs")}
        for k in range(n)
    ]  # fmt: skip
    if launch is not None:
        hosts[-1]["launch"] = launch
    return {"router": f"tcp/127.0.0.1:{_free_port()}", "hosts": hosts}


def _run(topo: Path, runs: Path, run_id: str, *extra: str, ns: str | None = None) -> dict:
    """``orchestrator run`` (in namespace ``ns``) to its end; its summary.json, exit status
    and stderr."""
    argv = [sys.executable, "-m", "orchestrator", "run", str(topo), "--runs-dir", str(runs)]
    argv += ["--run-id", run_id, *COMMON, *extra]
    if ns is not None:
        argv = ["ip", "netns", "exec", ns, *argv]
    done = subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=3 * WAIT_S)
    assert done.stdout, done.stderr[-3000:]
    return {"summary": json.loads(done.stdout), "rc": done.returncode, "err": done.stderr}


def _same_estimates(got: dict, want: dict) -> None:
    assert sum(r["missing"] for r in want["robots"].values()) == 0
    for rid, r in want["robots"].items():
        assert abs(got["robots"][rid]["estimate"] - r["estimate"]) <= 1e-12, rid
        g = got["robots"][rid]
        why = {k: (g[k], r[k]) for k in ("agreed_over", "missing", "late", "dropped")}
        assert abs(g["agreed"] - r["agreed"]) <= 1e-12, (rid, why)  # (two hosts, one host)


def _nothing_left(runs: Path, run_id: str, folders: Path) -> None:
    """No process of the run on any host, no worker folder, no private key."""
    assert pids_with(run_id) == []
    assert list(folders.iterdir()) == []  # every worker removed its folder (its keys too)
    assert list((runs / run_id / "credentials").rglob("*.key")) == []


# -- everywhere -----------------------------------------------------------------------------


def test_a_hosts_file_is_checked_with_one_line_per_mistake(tmp_path: Path) -> None:
    good = {"router": f"tcp/127.0.0.1:{_free_port()}", "hosts": [
        {"name": "a", "address": "127.0.0.1"}, {"name": "b", "address": "127.0.0.1"}]}  # fmt: skip
    cases = [
        ("{not json", "hosts file"),
        ([], "must be a JSON object"),
        ({**good, "hots": []}, "unknown key(s) ['hots']"),
        ({**good, "hosts": []}, "'hosts' must be a non-empty list"),
        ({**good, "hosts": [{"name": "a"}]}, "host 'a': address None"),
        ({**good, "hosts": [{"name": "a/b", "address": "x"}]}, "name 'a/b' must match"),
        ({**good, "hosts": [{"name": "a", "address": "x", "ssh": 1}]}, "unknown key(s) ['ssh']"),
        ({**good, "hosts": [{"name": "a", "address": "x", "launch": "ssh a"}]}, "launch must be"),
        ({**good, "hosts": good["hosts"] * 2}, "listed more than once"),
        ({**good, "robots": {"3": "c"}}, "robot '3' is placed on host 'c', which the file does"),
        ({**good, "robots": {"9": "a"}}, "robot(s) ['9'] are not in the topology"),
        ({"hosts": good["hosts"]}, "the hosts must reach the router"),
        ({**good, "router": "tcp/192.0.2.77:7447"}, "is not an address of this machine"),
    ]
    for k, (data, want) in enumerate(cases):
        path = _write(tmp_path / f"h{k}.json", data)
        with pytest.raises(ValueError) as info:
            Team(ring(6), runs_dir=tmp_path / "runs", hosts=path).plan()
        text = str(info.value)
        assert want in text and "\n" not in text and str(path) in text, (data, text)
    done = cli("run", "ring10", "--hosts", str(tmp_path / "h9.json"), "--runs-dir", str(tmp_path))
    assert done.returncode == 2 and done.stderr.count("\n") == 1, done.stderr
    assert "which the file does not list (hosts: a, b)" in done.stderr
    assert not (tmp_path / "runs").exists()
    with pytest.raises(ValueError, match="--hosts cannot be given with --netns"):
        Team(ring(6), hosts=tmp_path / "h0.json", netns=True).plan()
    with pytest.raises(ValueError, match="drop --spawn exec"):
        Team(ring(6), hosts=tmp_path / "h0.json", spawn="exec").plan()


def test_robots_are_placed_round_robin_unless_the_file_names_their_host(tmp_path: Path) -> None:
    data = _loopback_hosts(tmp_path, 3)
    data["robots"] = {"4": "h0"}
    plan = Team(ring(7), runs_dir=tmp_path / "runs", hosts=_write(tmp_path / "h.json", data)).plan()
    assert dict(plan.placement) == {
        "0": "h0", "1": "h1", "2": "h2", "3": "h0", "4": "h0", "5": "h2", "6": "h0"
    }  # fmt: skip
    assert plan.options.router == data["router"]  # the file's router, as --router
    flags = plan.hosted_flags("1", endpoints={"0": "tcp/h:1", "1": "tcp/h:2"}, router="tls/r:3")
    text = " ".join(flags)
    assert "--log robots/1.jsonl" in text and "--tls-key keys/1.key" in text
    assert "--weights weights/" in text and "--parent-pid" not in text  # the worker adds it
    assert not any(os.path.isabs(f) for f in flags)  # paths of the worker's own folder
    dry = plan.dry_run_text().splitlines()
    assert any(x.startswith("  1 (host h1): --id 1 ") and "--log robots/1.jsonl" in x for x in dry)


@pytest.mark.slow
def test_robots_on_two_hosts_of_this_machine_give_the_one_host_estimates(tmp_path: Path) -> None:
    runs, topo = tmp_path / "runs", tmp_path / "ring6.json"
    ring(6).write(topo)
    want = _run(topo, runs, "one")
    assert want["rc"] == 0, want["err"][-2000:]
    hosts = _write(tmp_path / "hosts.json", _loopback_hosts(tmp_path, 2))
    got = _run(topo, runs, "two", "--hosts", str(hosts))
    assert got["rc"] == 0, got["err"][-2000:]
    s = got["summary"]
    assert s["status"] == "ok" and s["security"]["tls"] and s["security"]["keys_removed"] == 9
    _same_estimates(s, want["summary"])
    for rid in s["robots"]:  # every log gathered into the run directory
        final = (runs / "two" / "robots" / f"{rid}.jsonl").read_text().splitlines()[-1]
        assert json.loads(final)["status"] == "done"
    _nothing_left(runs, "two", tmp_path / "hostdirs")


def test_a_worker_that_never_joins_is_one_line_and_its_robots_are_not_started(
    tmp_path: Path,
) -> None:
    runs, topo = tmp_path / "runs", tmp_path / "ring6.json"
    ring(6).write(topo)
    hosts = _write(tmp_path / "hosts.json", _loopback_hosts(tmp_path, 2, launch=["false"]))
    got = _run(topo, runs, "bad", "--hosts", str(hosts))
    assert got["rc"] == 3, got["err"][-2000:]
    lines = [x for x in got["err"].splitlines() if x.startswith("orchestrator: host h1:")]
    assert len(lines) == 1 and "exited with status 1 before it joined" in lines[0], got["err"]
    s = got["summary"]
    assert s["status"] == "not-ready"
    why = {rid: r["why"] for rid, r in s["robots"].items()}
    assert all(why[r].startswith("not started: host h1: its worker (false ") for r in "135"), why
    assert all(why[r] == "not started: host(s) h1 never joined" for r in "024"), why
    assert all(r["pid"] is None for r in s["robots"].values())
    _nothing_left(runs, "bad", tmp_path / "hostdirs")


def test_a_sigkilled_orchestrator_leaves_nothing_on_any_host(tmp_path: Path) -> None:
    from orchestrator.testing import poll_for

    runs, topo = tmp_path / "runs", tmp_path / "ring6.json"
    ring(6).write(topo)
    hosts = _write(tmp_path / "hosts.json", _loopback_hosts(tmp_path, 2))
    argv = [sys.executable, "-m", "orchestrator", "run", str(topo), "--runs-dir", str(runs),
            "--run-id", "killed", *COMMON, "--hosts", str(hosts), "--period-ms", "300"]  # fmt: skip
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:  # six robots, two zygotes, two workers
        poll_for(lambda: len(pids_with("killed")) >= 10, WAIT_S, what="the run's processes")
    finally:
        proc.kill()
        proc.wait(timeout=WAIT_S)
    try:
        poll_for(lambda: pids_with("killed") == [], WAIT_S, what="no process of the run")
        poll_for(lambda: not any((tmp_path / "hostdirs").iterdir()), WAIT_S, what="no folder")
    finally:  # on failure: what is left, by PID
        for pid in pids_with("killed"):
            os.kill(pid, 9)


def test_a_worker_reports_each_fork_and_exit_once() -> None:
    from orchestrator.worker import Reports

    reports = Reports()
    first = reports.due({"a": 11, "b": 12}, {11: 0})
    assert first == [{"event": "spawned", "id": "a", "pid": 11},
                     {"event": "spawned", "id": "b", "pid": 12},
                     {"event": "exit", "pid": 11, "returncode": 0}]  # fmt: skip
    assert reports.due({"a": 11, "b": 12}, {11: 0}) == []  # nothing new: nothing sent
    assert reports.due({"a": 11, "b": 12}, {11: 0, 12: -9}) == [
        {"event": "exit", "pid": 12, "returncode": -9}
    ]
    assert Reports().due({"a": 11}, {11: 0}) == first[:1] + first[2:]  # a rejoined worker's


def _worker_pid(run_id: str, host: str) -> int | None:
    """The PID of host ``host``'s worker in run ``run_id`` (its command line names it)."""
    for pid in pids_with(run_id):
        try:
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if b"orchestrator.worker" in argv and host.encode() in argv:
            return pid
    return None


def _robot_went(folders: Path, run_id: str, host: str) -> bool:
    """A robot of ``host`` logged the start signal (its worker's folder holds the logs)."""
    logs = folders.glob(f"gnnl2-{run_id}-{host}-*/robots/*.jsonl")
    return any('"type":"go"' in p.read_text() for p in logs)


def _run_with_worker_fault(tmp_path: Path, run_id: str, fault: Any) -> dict:
    """Six robots over two hosts of this machine, rounds of 400 ms; once a robot of h1
    logged the start signal, ``fault(pid)`` on h1's worker; the run's summary and stderr."""
    from orchestrator.testing import poll_for

    runs, topo = tmp_path / "runs", tmp_path / "ring6.json"
    ring(6).write(topo)
    hosts = _write(tmp_path / "hosts.json", _loopback_hosts(tmp_path, 2))
    argv = [sys.executable, "-m", "orchestrator", "run", str(topo), "--runs-dir", str(runs),
            "--run-id", run_id, *COMMON, "--hosts", str(hosts), "--period-ms", "400",
            "--lease-ms", "1000"]  # fmt: skip
    proc = subprocess.Popen(argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        folders = tmp_path / "hostdirs"
        poll_for(lambda: _robot_went(folders, run_id, "h1"), WAIT_S, what="the rounds on h1")
        pid = _worker_pid(run_id, "h1")
        assert pid is not None
        fault(pid)
        out, err = proc.communicate(timeout=3 * WAIT_S)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=WAIT_S)
    assert out, err[-3000:]
    return {"summary": json.loads(out), "rc": proc.returncode, "err": err}


def _stop_for_three_leases(pid: int) -> None:
    os.kill(pid, signal.SIGSTOP)
    try:
        time.sleep(3.0)  # deliberate: the fault's duration (three leases of this run)
    finally:
        os.kill(pid, signal.SIGCONT)


@pytest.mark.slow
def test_a_worker_that_loses_its_router_link_for_a_while_loses_no_robot(tmp_path: Path) -> None:
    """Its worker stopped (SIGSTOP) for three leases: the router drops its link and its
    token goes, its robots run on; resumed, it dials the router again and reports anew.
    The run ends ok, every robot done, and one line names the host and the outage."""
    got = _run_with_worker_fault(tmp_path, "cut", _stop_for_three_leases)
    assert got["rc"] == 0, got["err"][-3000:]
    s = got["summary"]
    assert s["status"] == "ok" and all(r["status"] == "done" for r in s["robots"].values())
    lines = [w["message"] for w in s["warnings"] if w["kind"] == "host"]
    assert len(lines) == 1, s["warnings"]
    assert lines[0].startswith("host h1: its worker's link to the router was lost at ")
    assert " and back " in lines[0] and "not back" not in lines[0], lines[0]
    _nothing_left(tmp_path / "runs", "cut", tmp_path / "hostdirs")


@pytest.mark.slow
def test_a_worker_killed_during_the_rounds_is_one_line_naming_its_robots(tmp_path: Path) -> None:
    """A SIGKILLed worker takes its robots along (its zygote's parent-death signal): they
    are counted killed, and one line says which host, when and why."""
    got = _run_with_worker_fault(tmp_path, "gone", lambda pid: os.kill(pid, signal.SIGKILL))
    s = got["summary"]
    host = [w for w in s["warnings"] if w["kind"] == "host"]
    assert len(host) == 1, s["warnings"]
    assert host[0]["message"].startswith("host h1: its worker exited with status -9 at ")
    assert host[0]["message"].endswith("its 3 robot(s) counted killed"), host[0]["message"]
    assert sorted(host[0]["robots"]) == ["1", "3", "5"]
    assert all(s["robots"][r]["status"] != "done" for r in "135"), s["robots"]
    assert pids_with("gone") == []


# -- namespaces as hosts ------------------------------------------------------------------


@pytest.fixture
def lab(tmp_path: Path) -> Iterator[Lab]:
    the_lab = Lab(4, tag=f"{os.getpid() % 100000}")
    the_lab.remove()  # what a crashed test of this pid's name left
    try:
        the_lab.create()
        yield the_lab
    finally:
        the_lab.remove()
        assert the_lab.left() == []


def _faults_on_every_host(team: Topology) -> list[str]:
    """A fault on a robot of each host (round robin: robot k is on host k mod 4): a kill at
    a time (h0), a stall at a round (h1), a stall at a time (h2), a kill at a round (h3)."""
    ids = team.ids
    return ["--kill", f"robot={ids[0]},time=0.2", "--stall", f"robot={ids[1]},round=2,ms=600",
            "--stall", f"robot={ids[2]},time=0.3,ms=500", "--kill", f"robot={ids[3]},round=2",
            "--period-ms", "60"]  # fmt: skip


def _check_faults(s: dict, team: Topology) -> None:
    ids = team.ids
    assert s["robots"][ids[0]]["status"] == "killed" and s["robots"][ids[3]]["status"] == "killed"
    assert s["robots"][ids[1]]["status"] == "done" and s["robots"][ids[2]]["status"] == "done"
    events = {(str(f["fault"]["robot"]), e["event"]) for f in s["faults"] for e in f["fired"]}
    want = {(ids[0], "SIGKILL"), (ids[2], "SIGSTOP"), (ids[2], "SIGCONT"), (ids[1], "SIGCONT")}
    assert want <= events, events
    assert (ids[1], "seen stopped") in events  # its worker saw the agent stop itself
    alive = [r for r in ids if r not in (ids[0], ids[3])]
    assert all(s["robots"][r]["status"] == "done" for r in alive)


def _over_the_lab(tmp_path: Path, lab: Lab, team: Topology) -> None:
    runs, topo = tmp_path / "runs", tmp_path / "team.json"
    team.write(topo)
    folders = tmp_path / "hostdirs"
    folders.mkdir()
    hosts = lab.write_hosts_file(tmp_path / "hosts.json", 17448, sys.executable, folders)
    want = _run(topo, runs, "one")
    assert want["rc"] == 0, want["err"][-2000:]
    got = _run(topo, runs, "four", "--hosts", str(hosts), ns=lab.orch)
    assert got["rc"] == 0, got["err"][-2000:]
    s = got["summary"]
    assert s["status"] == "ok" and s["options"]["router"] == "tls/192.0.2.1:17448"
    _same_estimates(s, want["summary"])
    _nothing_left(runs, "four", folders)
    faulty = _run(topo, runs, "faults", "--hosts", str(hosts), *_faults_on_every_host(team),
                  ns=lab.orch)  # fmt: skip
    assert faulty["rc"] == 0, faulty["err"][-2000:]
    _check_faults(faulty["summary"], team)
    _nothing_left(runs, "faults", folders)


@needs_netns
@pytest.mark.slow
def test_eight_robots_over_four_namespace_hosts(tmp_path: Path, lab: Lab) -> None:
    _over_the_lab(tmp_path, lab, random_geometric(8, 0.6, seed=2))


@pytest.mark.slow
@pytest.mark.scale
@needs_netns
def test_a_hundred_robots_over_four_namespace_hosts(tmp_path: Path, lab: Lab) -> None:
    """Opt-in (GNNL2_SCALE_TESTS=1): 100 robots, 25 on each host, TLS on."""
    _over_the_lab(tmp_path, lab, random_geometric(100, 0.2, seed=3))
