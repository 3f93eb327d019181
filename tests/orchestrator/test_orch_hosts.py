"""Robots on other hosts under the default TLS (issue 26, points 1 and 2).

Certificates name every address a process is dialled at; a robot that never gets ready is
reported in one line with the reason (orchestrator/reach.py, from TLS probes); a robot the
orchestrator does not start gets a bundle (orchestrator/bundle.py) with everything it
needs. The end-to-end runs need root and ``ip netns``: two namespaces of this test's own,
"the orchestrator's host" and "the robot's host", joined by one veth link with addresses of
TEST-NET-1 (192.0.2.0/24), loopback only inside each; every one is removed, also on failure.
"""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
import threading
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S

from agent.config import parse_args
from agent.security import tls_probe
from orchestrator import bundle, credentials
from orchestrator.control import Control
from orchestrator.generate import ring
from orchestrator.netns import network as netns
from orchestrator.team import Team
from orchestrator.topology import Topology

WHY = netns.unavailable()
needs_netns = pytest.mark.skipif(WHY is not None, reason=f"no network namespaces here: {WHY}")
ORCH, ROBOT, ABSENT = "192.0.2.1", "192.0.2.2", "192.0.2.9"  # TEST-NET-1: no real host
ROUTER = f"tcp/{ORCH}:17448"
VENV_BIN = str(Path(sys.executable).parent)


def _sans(cert: Path) -> set[str]:
    from cryptography import x509

    ext = x509.load_pem_x509_certificate(cert.read_bytes()).extensions
    san = ext.get_extension_for_class(x509.SubjectAlternativeName).value
    ips = {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
    return ips | set(san.get_values_for_type(x509.DNSName))


def _team(remote: dict[str, str], n: int = 6) -> Topology:
    """A ring of ``n``; robot -> endpoint for the robots on another host."""
    topo = ring(n)
    robots = tuple(replace(r, endpoint=remote.get(r.id)) for r in topo.robots)
    return replace(topo, robots=robots, name=f"ring{n}")


# -- everywhere -----------------------------------------------------------------------------


def test_certificates_name_the_router_host_and_each_remote_endpoint_as_ip_or_dns(
    tmp_path: Path,
) -> None:
    assert credentials.reached_at("tls/192.0.2.1:17448") == ["192.0.2.1"]
    assert credentials.reached_at("tcp/robot7.lab:7447") == ["robot7.lab"]
    assert credentials.reached_at("tcp/[2001:db8::7]:7447") == ["2001:db8::7"]
    assert credentials.reached_at("tls/127.0.0.1:7447") == [] == credentials.reached_at(None)
    anywhere = credentials.reached_at("tcp/0.0.0.0:17448")  # every interface: this host's names
    import socket

    assert anywhere[0] == "0.0.0.0" and socket.gethostname() in anywhere
    # what the run makes of them (orchestrator/runner.py): SANs, IP or DNS
    creds = credentials.make(
        tmp_path / "c", ["4", "5"], {"5": credentials.reached_at("tcp/robot5.lab:7447")},
        router_hosts=credentials.reached_at(ROUTER),
    )  # fmt: skip
    assert _sans(creds.orchestrator.cert) == {"localhost", "127.0.0.1", ORCH}
    assert _sans(creds.robot("5").cert) == {"localhost", "127.0.0.1", "robot5.lab"}
    assert _sans(creds.robot("4").cert) == {"localhost", "127.0.0.1"}


def test_the_probe_names_a_certificate_missing_the_address_and_an_address_nobody_answers(
    tmp_path: Path,
) -> None:
    # a real zenoh router on 127.0.0.2 (loopback, but not an address the run's certificates
    # name by default): a robot dialling it fails its handshake, and the probe says why
    ids = ["1", "2"]
    for names, want in (((), "IP address mismatch"), (["127.0.0.2"], None)):
        creds = credentials.make(tmp_path / f"c{len(names)}", ids, router_hosts=names)
        o, r = creds.orchestrator, creds.robot("1")
        tls = (str(creds.ca), str(o.cert), str(o.key))
        with_port = f"tls/127.0.0.2:{_free_port()}"
        ctl = Control("hosts", with_port, tls=tls).open()
        try:
            why = tls_probe(with_port, str(creds.ca), str(r.cert), str(r.key))
        finally:
            ctl.close()
        assert (why is None) if want is None else (want in why and with_port in why), why
    nobody = f"tls/127.0.0.2:{_free_port()}"
    why = tls_probe(nobody, str(creds.ca), str(r.cert), str(r.key))
    assert why == f"{nobody}: connection refused (nothing listens there)"


def test_robots_that_cannot_join_the_router_are_each_told_why(tmp_path: Path) -> None:
    from orchestrator import reach

    plan = Team(_team({"2": "tcp/192.0.2.2:7447"}, n=4), runs_dir=tmp_path / "runs").plan()
    creds = plan.credentials
    assert creds is not None
    credentials.make(creds.root, plan.topology.ids)  # names no 127.0.0.2: the router's fails
    o = creds.orchestrator
    router = f"tls/127.0.0.2:{_free_port()}"
    ctl = Control("hosts", router, tls=(str(creds.ca), str(o.cert), str(o.key))).open()
    try:
        why = reach.why_not_ready(plan, router, {"2": "tcp/192.0.2.2:7447"}, {"0"}, {"0", "1"})
    finally:
        ctl.close()
    line = f"cannot join the router at {router}: TLS handshake failed: certificate verify failed"
    assert set(why) == {"1", "2", "3"} and all(w.startswith(line) for w in why.values()), why
    assert reach.why_not_ready(plan, router, {}, set(plan.topology.ids), set()) == {}


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_a_bundle_holds_the_robots_whole_config_with_paths_inside_it(tmp_path: Path) -> None:
    plan = Team(
        _team({"5": f"tcp/{ROBOT}:7447"}),
        runs_dir=tmp_path / "runs",
        seed=3,
    ).plan()
    creds = plan.credentials
    assert creds is not None
    credentials.make(creds.root, plan.topology.ids)
    cfg = plan.agent_config(
        "5", endpoints={"5": f"tcp/{ROBOT}:7447"}, router=plan.endpoint(ROUTER), log="x.jsonl"
    )
    dest = tmp_path / "b5"
    command = bundle.write(dest, cfg, extra=["--lease-ms", "2000"])
    assert command == [
        "python3",
        "-m",
        "agent",
        "--robot-config",
        "robot.json",
        "--lease-ms",
        "2000",
    ]
    assert (dest / "command").read_text().split() == command
    assert not any(os.path.isabs(a) for a in command)
    names = sorted(p.name for p in dest.iterdir())
    weights = Path(plan.options.weights).name
    assert names == sorted(["robot.json", "command", "ca.pem", "robot.pem", "robot.key", weights])
    assert (dest / "robot.key").stat().st_mode & 0o777 == 0o600
    data = json.loads((dest / "robot.json").read_text())
    assert not any(isinstance(v, str) and v.startswith("/") for v in data.values()), data
    cwd = os.getcwd()
    os.chdir(dest)  # the command runs from inside the bundle
    try:
        got = parse_args(command[3:])
        got.check_files()
    finally:
        os.chdir(cwd)
    want = replace(
        cfg, log="robot.jsonl", weights=weights, tls_ca="ca.pem", tls_cert="robot.pem",
        tls_key="robot.key", parent_pid=None, lease_ms=2000,
    )  # fmt: skip
    assert got == want
    assert (dest / "ca.pem").read_bytes() == creds.ca.read_bytes()
    assert (dest / "robot.key").read_bytes() == creds.robot("5").key.read_bytes()


def test_the_bundle_command_copies_a_bundle_and_refuses_one_line_when_it_cannot(
    tmp_path: Path,
) -> None:
    run_dir = tmp_path / "run"
    (run_dir / "robots").mkdir(parents=True)
    creds = credentials.make(run_dir / "credentials", ["1", "2"])
    c = creds.robot("2")
    cfg = parse_args(
        ["--id", "2", "--neighbors", "1", "--run-id", "r", "--estimator", "classical",
         "--tls-ca", str(creds.ca), "--tls-cert", str(c.cert), "--tls-key", str(c.key),
         "--listen", "tls/192.0.2.2:7447"]
    )  # fmt: skip
    bundle.for_run(run_dir, "2", cfg)
    assert (run_dir / "robots" / "2.jsonl").is_symlink()
    assert bundle.path(run_dir, "2") / "robot.key" in creds.keys()  # deleted with the run's

    def cli(*args: str) -> subprocess.CompletedProcess:
        argv = [sys.executable, "-m", "orchestrator", "bundle", str(run_dir), *args]
        return subprocess.run(argv, cwd=REPO, capture_output=True, text=True, timeout=WAIT_S)

    done = cli("2", "-o", str(tmp_path / "out"))
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "python3 -m agent --robot-config robot.json"
    assert (tmp_path / "out" / "robot.key").stat().st_mode & 0o777 == 0o600
    for args, why in (
        (("1", "-o", str(tmp_path / "o1")), "no bundle for robot '1'"),
        (("2", "-o", str(tmp_path / "out")), "exists and is not an empty folder"),
        (("../run/bundles/2", "-o", str(tmp_path / "o3")), "robot id"),
    ):
        done = cli(*args)
        assert done.returncode == 2 and why in done.stderr and done.stderr.count("\n") == 1
    credentials.remove_keys(creds)
    assert not (bundle.path(run_dir, "2") / "robot.key").exists()
    done = cli("2", "-o", str(tmp_path / "o2"))
    assert done.returncode == 2 and "the private key is gone" in done.stderr


# -- two hosts: network namespaces -----------------------------------------------------------


class Hosts:
    """Two namespaces of this test: ``a`` (the orchestrator's host, ORCH) and ``b`` (the
    robot's host, ROBOT), one veth link between them, loopback up inside each."""

    def __init__(self) -> None:
        tag = f"{os.getpid() % 100000}"
        self.a, self.b = f"hosts-{tag}-a", f"hosts-{tag}-b"

    def create(self) -> None:
        for ns in (self.a, self.b):
            netns.ip("netns", "add", ns)
            netns.ip("link", "set", "lo", "up", netns=ns)
        netns.ip("link", "add", "name", "va", "netns", self.a, "type", "veth", "peer", "name", "vb",
                 "netns", self.b)  # fmt: skip
        for ns, dev, addr in ((self.a, "va", ORCH), (self.b, "vb", ROBOT)):
            netns.ip("addr", "add", f"{addr}/24", "dev", dev, netns=ns)
            netns.ip("link", "set", dev, "up", netns=ns)

    def remove(self) -> None:
        for ns in (self.a, self.b):
            pids = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
            for pid in pids.stdout.split():
                try:
                    os.kill(int(pid), 9)
                except (ProcessLookupError, ValueError):
                    pass
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def left(self) -> list[str]:
        return [n for n in netns.namespaces() if n in (self.a, self.b)]


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    h = Hosts()
    h.remove()  # a previous run of this pid's name (a crashed test)
    try:
        h.create()
        yield h
    finally:
        h.remove()
        assert h.left() == []


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PATH"] = f"{VENV_BIN}:{env.get('PATH', '')}"  # the bundle's python3: this project's
    return env


def _orchestrate(
    ns: str | None, topo: Path, runs: Path, run_id: str, *extra: str
) -> subprocess.Popen:
    argv = [sys.executable, "-m", "orchestrator", "run", str(topo), "--runs-dir", str(runs)]
    argv += ["--weights", str(REPO / "weights/local-T4.l2w"), "--run-id", run_id, "--json"]
    argv += ["--no-picture", "--no-progress", "--round-timeout-ms", "10000", "--seed", "5"]
    argv += ["--agree-rounds", "10", *extra]
    if ns is not None:
        argv = ["ip", "netns", "exec", ns, *argv]
    return subprocess.Popen(
        argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=_env()
    )


def _bundle_lines(proc: subprocess.Popen, want: int) -> tuple[list[str], threading.Thread]:
    """Read the orchestrator's stderr in a thread until ``want`` 'start robot' lines."""
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")))
    reader.start()
    from orchestrator.testing import poll_for

    poll_for(
        lambda: sum(x.startswith("start robot ") for x in lines) >= want or proc.poll() is not None,
        WAIT_S,
        what="the by-hand lines",
    )
    return [x for x in lines if x.startswith("start robot ")], reader


def _end(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait(timeout=WAIT_S)


@needs_netns
def test_a_robot_on_another_host_joins_under_tls_from_its_bundle(
    tmp_path: Path, hosts: Hosts
) -> None:
    runs = tmp_path / "runs"
    local_topo, remote_topo = tmp_path / "local.json", tmp_path / "remote.json"
    _team({}).write(local_topo)
    _team({"5": f"tcp/{ROBOT}:7447"}).write(remote_topo)
    local = _orchestrate(None, local_topo, runs, "local")
    out, err = local.communicate(timeout=WAIT_S)
    assert local.returncode == 0, err
    want = json.loads(out)["robots"]
    proc = _orchestrate(hosts.a, remote_topo, runs, "hosts", "--router", ROUTER)
    started: list[subprocess.Popen] = []
    reader = None
    try:
        lines, reader = _bundle_lines(proc, 1)
        assert len(lines) == 1, lines
        head, command = lines[0].rstrip("\n").split(": ", 1)
        assert head == f"start robot 5 by hand in its bundle {bundle.path(runs / 'hosts', '5')}"
        assert command == "python3 -m agent --robot-config robot.json"
        assert str(tmp_path) not in command and str(REPO) not in command
        # what the user does: copy the bundle to the robot's host, run the command in it
        there = tmp_path / "robot-host"
        done = subprocess.run(
            [sys.executable, "-m", "orchestrator", "bundle", str(runs / "hosts"), "5", "-o",
             str(there)], cwd=REPO, capture_output=True, text=True, timeout=WAIT_S,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr
        robot = subprocess.Popen(
            ["ip", "netns", "exec", hosts.b, *shlex.split(command)],
            cwd=there, env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True,
        )  # fmt: skip
        started.append(robot)
        out, _ = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 0, out[-2000:]
        got = json.loads(out)
        assert got["status"] == "ok" and got["security"]["tls"] is True
        assert got["options"]["router"] == f"tls/{ORCH}:17448"
        assert got["robots"]["5"]["remote"] and got["robots"]["5"]["why"] is None
        assert sum(r["missing"] for r in want.values()) == 0
        for rid, r in want.items():
            assert abs(got["robots"][rid]["estimate"] - r["estimate"]) <= 1e-12, rid
            assert abs(got["robots"][rid]["agreed"] - r["agreed"]) <= 1e-12, rid
        assert robot.wait(timeout=WAIT_S) == 0
        final = [json.loads(x) for x in (there / "robot.jsonl").read_text().splitlines()][-1]
        assert final["type"] == "final" and final["status"] == "done"  # its log, on its host
        assert not (runs / "hosts" / "bundles" / "5" / "robot.key").exists()  # keys deleted
    finally:
        _end(proc, *started)
        if reader is not None:
            reader.join(timeout=WAIT_S)


@needs_netns
@pytest.mark.slow
def test_robots_that_never_join_are_reported_with_the_reason(tmp_path: Path, hosts: Hosts) -> None:
    # robot 5 starts on its host from another run's bundle (stale credentials: its TLS
    # handshake fails); robot 2's address answers nobody; their neighbours wait for them
    # (a robot is ready once it sees each neighbour's alive token)
    runs = tmp_path / "runs"
    topo = tmp_path / "remote.json"
    _team({"5": f"tcp/{ROBOT}:7447", "2": f"tcp/{ABSENT}:7447"}).write(topo)
    old = tmp_path / "old"
    (old / "robots").mkdir(parents=True)
    stale = credentials.make(old / "credentials", ["5"])
    cfg = parse_args(
        ["--id", "5", "--neighbors", "4,0", "--run-id", "fail", "--estimator", "classical",
         "--tls-ca", str(stale.ca), "--tls-cert", str(stale.robot("5").cert),
         "--tls-key", str(stale.robot("5").key), "--listen", f"tls/{ROBOT}:7447",
         "--connect", f"tls/{ORCH}:17448", "--ready-timeout-s", str(WAIT_S)]
    )  # fmt: skip
    command = bundle.for_run(old, "5", cfg)
    proc = _orchestrate(hosts.a, topo, runs, "fail", "--router", ROUTER, "--ready-timeout-s", "6")
    robot = subprocess.Popen(
        ["ip", "netns", "exec", hosts.b, *command], cwd=bundle.path(old, "5"), env=_env(),
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        out, err = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 3, err[-2000:]
        got = json.loads(out)
        assert got["status"] == "not-ready"
        why = {rid: r["why"] for rid, r in got["robots"].items()}
        assert why["5"].startswith(f"never arrived: tls/{ROBOT}:7447: TLS handshake failed: ")
        assert "certificate verify failed" in why["5"], why["5"]
        assert why["2"].startswith(f"never arrived: tls/{ABSENT}:7447: "), why["2"]
        assert why["1"] == why["3"] == "waits for neighbour(s) 2 (never seen alive)"
        assert why["0"] == why["4"] == "waits for neighbour(s) 5 (never seen alive)"
        assert all(r["status"] == "not-ready" for r in got["robots"].values())
        # the report says the same, one line per robot
        from orchestrator.results.report import format_report
        from orchestrator.results.summary import load_summary

        report = format_report(load_summary(runs / "fail" / "summary.json"))
        assert f"robot 5: {why['5']}" in report.splitlines()
        assert f"robot 2: {why['2']}" in report.splitlines()
    finally:
        _end(proc, robot)
