"""--netns (issue 14): one network namespace per robot, link faults made by the network.

The layout, the fault vocabulary and the network injector are tested everywhere; the runs
need root and ``ip netns`` and are skipped with the reason where those are missing. Every
run must leave no namespace, no link and no marker behind (`assert_clean`).
"""

from __future__ import annotations

import json
import os
import shlex
import signal
import subprocess
import sys
import threading
from pathlib import Path

import pytest
from conftest import REPO, WAIT_S
from test_orch_moving import TEAM, exact, neighbours, rounds_of

from agent.trajectory import read_trajectory
from agent.world import timeline
from orchestrator.faults import FaultError, parse_flag
from orchestrator.formats import load_topology
from orchestrator.generate import random_geometric, ring
from orchestrator.inject import FaultSchedule, NetInjector
from orchestrator.netns import network as netns
from orchestrator.netns.network import Layout
from orchestrator.options import AUTO
from orchestrator.plan import NETWORK_FAULT_LEASE_MS
from orchestrator.team import Team
from orchestrator.testing import TeamFactory, poll_for

WHY = netns.unavailable()
needs_netns = pytest.mark.skipif(WHY is not None, reason=f"no network namespaces here: {WHY}")
WHY_RELAY = WHY or netns.relay_unavailable()
needs_relay = pytest.mark.skipif(WHY_RELAY is not None, reason=f"no relay here: {WHY_RELAY}")


def our_namespaces(tag: str | None = None) -> list[str]:
    return [n for n in netns.namespaces() if n.startswith(f"gl2-{tag or ''}")]


def assert_clean(tag: str) -> None:
    """Nothing of the run with layout tag ``tag`` is left: namespaces, links, marker."""
    assert our_namespaces(tag) == []
    links = subprocess.run(["ip", "-o", "link"], capture_output=True, text=True).stdout
    assert f"gl2{tag}" not in links
    assert not (netns.MARKERS / f"{tag}.json").exists()


# -- everywhere: layout, faults, injector -------------------------------------------------------


def test_layout_gives_each_link_its_own_addresses_and_short_device_names() -> None:
    topo = random_geometric(30, 0.35, seed=2)
    lay = Layout.plan(topo.ids, topo.links, relayed=[topo.links[0]], tag="abc123", hub_octet=211)
    seen: set[str] = set()
    for a, b in topo.links:
        ab, ba = lay.addr(a, b), lay.addr(b, a)
        assert ab != ba and not {ab, ba} & seen
        seen |= {ab, ba}
        assert lay.dial(a, b) == f"{ba}:{netns.LISTEN_PORT}"  # a reaches b at b's end
        assert f"{ab}:{netns.LISTEN_PORT}" in lay.listen(a)
    for rid in topo.ids:
        assert len(lay.listen(rid)) == len(topo.neighbors(rid))
        assert lay.hub_addr(rid).startswith("10.211.") and lay.hub_addr(rid) != lay.router_addr
        assert lay.hub_addr(rid) in lay.hosts(rid)
    assert len({lay.hub_addr(r) for r in topo.ids}) == len(topo)
    assert len(lay.host_dev) <= 15 and all(len(lay.dev(a, b)) <= 15 for a, b in topo.links)
    batch = lay.root_batch()
    a, b = topo.links[0]
    assert f"netns {lay.ns(a)}" in batch and f"name {lay.dev(a, b)} netns {lay.ns(a)}" not in batch
    a, b = topo.links[1]
    assert f"name {lay.dev(a, b)} netns {lay.ns(a)} address {lay.mac(a, b)} type veth" in batch
    assert lay.to_dict()["links"][0]["kind"] == "tap+relay"
    # fixed MACs, unique on each segment, and every neighbour entry written in advance as
    # permanent: the kernel's one neighbour table caps dynamic entries at 1,024 in all
    macs = [lay.mac(x, y) for x, y in topo.links] + [lay.mac(y, x) for x, y in topo.links]
    macs += [lay.mac(r) for r in topo.ids] + [lay.router_mac]
    assert len(set(macs)) == len(macs)
    for rid in topo.ids:
        mine = lay.robot_batch(rid)
        assert mine.count("nud permanent") == len(topo.neighbors(rid)) + 1  # links, router
        assert (
            "dynamic" not in mine and mine.count("addrgenmode none") == len(topo.neighbors(rid)) + 1
        )
    assert lay.root_batch().count("nud permanent") == len(topo)


def test_link_faults_need_netns_and_rounds_need_a_period() -> None:
    topo = ring(6)
    schedule = FaultSchedule((parse_flag("link-down", "link=0:1,from=1,until=3"),), topo, 4)
    with pytest.raises(FaultError, match="needs --netns"):
        schedule.check_network(False, 100.0)
    with pytest.raises(FaultError, match="needs --period-ms"):
        schedule.check_network(True, 0.0)
    schedule.check_network(True, 100.0)
    timed = FaultSchedule((parse_flag("link-loss", "link=*,p=5%,from_s=1"),), topo, 4)
    timed.check_network(True, 0.0)  # seconds need no period
    assert timed.relayed() == set(topo.links)
    with pytest.raises(FaultError, match="no link 0-3"):
        FaultSchedule((parse_flag("link-rate", "link=0:3,rate=1mbit"),), topo, 4)
    with pytest.raises(FaultError, match="two link-rate"):
        FaultSchedule(
            (
                parse_flag("link-rate", "link=0:1,rate=1mbit"),
                parse_flag("link-rate", "link=*,rate=2mbit"),
            ),
            topo,
            4,
        )


class FakeNet:
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def set_link(self, a: str, b: str, up: bool) -> None:
        self.calls.append(("link", a, b, up))

    def set_rate(self, a: str, b: str, rate: str | None) -> None:
        self.calls.append(("rate", a, b, rate))

    def impair(self, a: str, b: str, delay: float, jitter: float, loss: float) -> None:
        self.calls.append(("impair", a, b, delay, jitter, round(loss, 12)))


def test_the_network_injector_acts_half_a_period_before_the_round_and_composes_faults() -> None:
    topo = ring(4)
    faults = (
        parse_flag("link-down", "link=0:1,from=2,until=4"),
        parse_flag("partition", "groups=0:3,by=network,from=3,until=5"),
        parse_flag("link-loss", "link=*,p=50%,from_s=0.1,until_s=0.3"),
        parse_flag("link-delay", "link=1:2,ms=20,jitter=2"),
    )
    schedule = FaultSchedule(faults, topo, 8)
    net = FakeNet()
    inj = NetInjector(schedule, net, period_s=0.2)
    inj.due(0.0)  # the delay: whole run, acts before the start signal
    assert net.calls == [("impair", "1", "2", 20.0, 2.0, 0.0)]
    net.calls.clear()
    inj.due(0.29)  # loss on at 0.1 on every link (link 1-2 keeps its delay)
    assert ("impair", "1", "2", 20.0, 2.0, 0.5) in net.calls
    assert ("impair", "0", "1", 0.0, 0.0, 0.5) in net.calls
    net.calls.clear()
    inj.due(0.31)  # loss off at 0.3 = 1.5 periods: link 0-1 down for round 2 at the same time
    assert ("link", "0", "1", False) in net.calls and (
        "impair",
        "1",
        "2",
        20.0,
        2.0,
        0.0,
    ) in net.calls
    net.calls.clear()
    inj.due(0.51)  # partition from round 3 at 2.5 periods: links 0-1 (already down) and 2-3
    assert net.calls == [("link", "2", "3", False)]
    net.calls.clear()
    inj.due(0.71)  # link-down ends (until 4: 3.5 periods); 0-1 stays down: the partition holds it
    assert net.calls == []
    inj.due(0.91)  # the partition ends: both links up
    assert sorted(net.calls) == [("link", "0", "1", True), ("link", "2", "3", True)]
    assert inj.next_due() is None
    events = [(e["fault"], e["event"]) for e in inj.fired]
    assert events[0] == (3, "1 link impaired") and (1, "undone") in events


def test_netns_without_root_is_one_line_and_exit_2(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from orchestrator.__main__ import main

    monkeypatch.setattr(os, "geteuid", lambda: 1000)
    assert netns.unavailable() == (
        "--netns needs root (it creates network namespaces and links): run as root"
    )
    assert main(["run", str(REPO / "topologies/ring10.json"), "--netns", "--dry-run"]) == 2
    # cleanup still removes stale keys without root; the namespaces are said not checked
    capsys.readouterr()
    assert main(["cleanup", "--runs-dir", str(tmp_path)]) == 0
    assert capsys.readouterr().out.splitlines()[1].startswith("namespaces not checked (")
    assert main(["cleanup", "--runs-dir", str(tmp_path), "--all"]) == 2


# -- root: real namespaces --------------------------------------------------------------------


@needs_netns
@pytest.mark.slow
def test_a_netns_team_gives_the_loopback_estimates_and_leaves_nothing(team: TeamFactory) -> None:
    topo = random_geometric(8, 0.55, seed=4)
    common = {"picture": False, "seed": 2, "agree_rounds": 20, "round_timeout_ms": 10_000}
    loop = team(topo, **common).run()
    ns = team(topo, **common, netns=True).run()
    exe = team(topo, **common, netns=True, spawn="exec").run()
    assert loop.ok and ns.ok and exe.ok
    for s in (ns, exe):
        for rid in topo.ids:
            assert abs(s.robots[rid]["estimate"] - loop.robots[rid]["estimate"]) <= 1e-12
            assert abs(s.robots[rid]["agreed"] - loop.robots[rid]["agreed"]) <= 1e-12
        net = s["network"]
        assert len(net["robots"]) == 8 and len(net["links"]) == len(topo.links)
        assert net["removed"] == 9 and net["left"] == []
        assert_clean(net["tag"])


@needs_netns
@pytest.mark.slow
def test_a_link_taken_down_by_round_is_not_heard_in_exactly_those_rounds(
    team: TeamFactory,
) -> None:
    topo = ring(6)
    s = (
        # rounds of 600 ms, each waiting at most 400: a loaded machine still hears every
        # state of the links that stay up
        team(topo, picture=False, netns=True, period_ms=600, round_timeout_ms=400)
        .add(parse_flag("link-down", "link=0:1,from=1,until=3"))
        .run()
    )
    assert s.status == "ok"
    for rid, other in (("0", "1"), ("1", "0")):
        records = [
            json.loads(line)
            for line in Path(s.robots[rid]["log"]).read_text().splitlines()
            if '"type":"round"' in line
        ]
        missing = {r["round"] for r in records if other in r["missing"]}
        heard = {r["round"] for r in records if other in r["heard"]}
        assert {1, 2} <= missing and 0 in heard, (rid, missing, heard)
    others = [
        r["round"]
        for rid in ("2", "3", "4")
        for line in Path(s.robots[rid]["log"]).read_text().splitlines()
        if '"type":"round"' in line
        for r in [json.loads(line)]
        if r["missing"]
    ]
    assert others == []  # links not taken down lost nothing
    credit = [e for e in s["faults"][0]["fired"] if "unheard" in e][0]
    assert credit["unheard"] >= 4
    assert [e["event"] for e in s["faults"][0]["fired"] if "time_s" in e][:2] == [
        "1 link down",
        "undone",
    ]
    assert_clean(s["network"]["tag"])


@needs_relay
@pytest.mark.slow
def test_the_relay_carries_a_delayed_link_faithfully_and_loses_packets_on_a_lossy_one(
    team: TeamFactory,
) -> None:
    topo = ring(6)
    clean = team(topo, picture=False, period_ms=400, seed=1).run()
    s = (
        team(topo, picture=False, netns=True, period_ms=400, seed=1)
        .add(parse_flag("link-delay", "link=2:3,ms=10,jitter=2"))
        .add(parse_flag("link-loss", "link=4:5,p=20%"))
        .add(parse_flag("link-delay", "link=4:5,ms=5"))  # on the lossy link too
        .run()
    )
    assert clean.ok and s.ok
    relay = s["network"]["relay"]
    kinds = {tuple(x["ends"]): x["kind"] for x in s["network"]["links"]}
    assert kinds[("2", "3")] == kinds[("4", "5")] == "tap+relay"
    assert kinds[("0", "1")] == "veth"
    lossy = [e for e in s["faults"][1]["fired"] if "relay_lost" in e][0]
    assert lossy["relay_lost"] > 0 and lossy["relay_frames"] > lossy["relay_lost"]
    delayed = [e for e in s["faults"][0]["fired"] if "relay_frames" in e][0]
    assert "relay_lost" not in delayed and delayed["relay_delayed"] > 0
    # the loss coin's frames are the loss fault's, not those of a delay on the same link
    both = [e for e in s["faults"][2]["fired"] if "relay_frames" in e][0]
    assert "relay_lost" not in both and "lost" not in both["event"]
    assert both["relay_frames"] == lossy["relay_frames"] and both["relay_delayed"] > 0
    assert sum(d["delayed"] for link in relay.values() for d in link.values()) > 0
    for rid in ("0", "1", "2", "3"):  # away from the lossy link: nothing late, same numbers
        # robots 0-3 hear 4/5 only through 3-4 and 0-5, which are clean veths
        assert s.robots[rid]["missing"] == 0, rid
    if all(s.robots[r]["missing"] == 0 for r in topo.ids):  # TCP hid every loss in time
        for rid in topo.ids:
            assert abs(s.robots[rid]["estimate"] - clean.robots[rid]["estimate"]) <= 1e-12
    assert_clean(s["network"]["tag"])


def _cli(runs: Path, run_id: str, *extra: str) -> subprocess.Popen:
    argv = [sys.executable, "-m", "orchestrator", "run", str(REPO / "topologies/ring10.json")]
    argv += ["--weights", str(REPO / "weights/local-T4.l2w"), "--runs-dir", str(runs)]
    argv += ["--run-id", run_id, "--no-picture", "--no-progress", "--netns", *extra]
    return subprocess.Popen(
        argv, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _tag(runs: Path, run_id: str) -> str:
    path = runs / run_id / "network.json"
    poll_for(path.exists, WAIT_S, what="network.json")
    return str(json.loads(path.read_text())["tag"])


@needs_netns
@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM, signal.SIGKILL])
def test_every_exit_path_removes_the_network(tmp_path: Path, sig: signal.Signals) -> None:
    run_id = f"netns-{sig.name}-{os.getpid()}"
    proc = _cli(tmp_path, run_id, "--period-ms", "10000")
    try:
        tag = _tag(tmp_path, run_id)
        poll_for(lambda: (tmp_path / run_id / "robots").is_dir(), WAIT_S, what="robots")
        poll_for(
            lambda: (
                all(
                    '"type":"go"' in p.read_text()
                    for p in (tmp_path / run_id / "robots").glob("*.jsonl")
                )
                and len(list((tmp_path / run_id / "robots").glob("*.jsonl"))) == 10
            ),
            WAIT_S,
            what="the rounds to start",
        )
        assert len(our_namespaces(tag)) == 11
        proc.send_signal(sig)
        proc.communicate(timeout=WAIT_S)
        if sig == signal.SIGKILL:  # nothing could clean up: the sweep does
            assert len(our_namespaces(tag)) == 11
            poll_for(lambda: not netns._owner_alive(tag), WAIT_S, what="the owner to be gone")
            done = subprocess.run(
                [sys.executable, "-m", "orchestrator", "cleanup"],
                cwd=REPO,
                capture_output=True,
                text=True,
                timeout=WAIT_S,
            )
            assert done.returncode == 0 and "removed 11 namespace(s)" in done.stdout
        else:
            assert proc.returncode == 130
            summary = json.loads((tmp_path / run_id / "summary.json").read_text())
            assert summary["status"] == "interrupted" and summary["network"]["left"] == []
        assert_clean(tag)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=WAIT_S)
        netns.sweep()


@needs_netns
def test_a_crash_inside_the_run_still_removes_the_network(team: TeamFactory) -> None:
    t = team(ring(4), picture=False, netns=True)
    run = t.start()
    tag = run.plan.layout.tag
    assert len(our_namespaces(tag)) == 5
    with pytest.raises(RuntimeError, match="boom"), run:
        raise RuntimeError("boom")
    assert_clean(tag)


@needs_netns
@pytest.mark.slow
def test_robots_started_by_hand_in_their_namespaces_give_the_all_local_estimates(
    tmp_path: Path,
) -> None:
    # no period and a long round timeout: every round waits for every state, so the estimates
    # do not depend on timing (a 100 ms period once missed a state on a loaded machine)
    period = ["--round-timeout-ms", "10000", "--seed", "5", "--agree-rounds", "10"]
    local = _cli(tmp_path, "local", *period, "--json")
    out, err = local.communicate(timeout=WAIT_S)
    assert local.returncode == 0, err
    want = json.loads(out)["robots"]
    hand = ["5", "6", "7", "8", "9"]
    proc = _cli(tmp_path, "byhand", *period, "--json", "--by-hand", ",".join(hand))
    started: list[subprocess.Popen] = []
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stderr.readline, "")))
    reader.start()
    try:
        prefix = "start robot "
        poll_for(
            lambda: sum(line.startswith(prefix) for line in lines) == len(hand),
            WAIT_S,
            what="the by-hand commands",
        )
        env = dict(os.environ, PATH=f"{Path(sys.executable).parent}:{os.environ['PATH']}")
        for line in lines:
            if line.startswith(prefix):
                head, command = line.rstrip("\n").split(": ", 1)
                cmd, where = shlex.split(command), head.split(" in its bundle ", 1)[1]
                assert cmd[:3] == ["ip", "netns", "exec"]  # its own namespace
                config = json.loads((Path(where) / "robot.json").read_text())
                addrs = [*config["listen"], *config["connect"]]
                assert addrs and not any(a.startswith(("tls/127.", "tcp/127.")) for a in addrs)
                started.append(
                    subprocess.Popen(cmd, cwd=where, env=env, stdout=subprocess.DEVNULL)
                )  # from inside its bundle (orchestrator/bundle.py)
        out, _ = proc.communicate(timeout=WAIT_S)
        assert proc.returncode == 0
        got = json.loads(out)
        assert sum(r["missing"] for r in got["robots"].values()) == 0
        assert sum(r["missing"] for r in want.values()) == 0
        for rid, r in want.items():
            assert abs(got["robots"][rid]["estimate"] - r["estimate"]) <= 1e-12, rid
            assert abs(got["robots"][rid]["agreed"] - r["agreed"]) <= 1e-12, rid
        for p in started:
            assert p.wait(timeout=WAIT_S) == 0
        assert_clean(got["network"]["tag"])
    finally:
        for p in [proc, *started]:
            if p.poll() is None:
                p.kill()
                p.wait(timeout=WAIT_S)
        reader.join(timeout=WAIT_S)
        netns.sweep()


@needs_netns
@pytest.mark.slow
def test_a_link_down_longer_than_the_lease_looks_like_a_death_then_revives(
    team: TeamFactory,
) -> None:
    topo = ring(6)
    s = (
        team(
            topo,
            picture=False,
            netns=True,
            period_ms=800,
            round_timeout_ms=700,
            lease_ms=1000,
            agree_rounds=30,
        )  # fmt: skip
        # down 1.5 s (past the 1 s lease) while the 4 model rounds run (0-3.2 s); zenoh redials
        # within about a second of the link coming back, and the agreement rounds from 3.2 s
        # on (at least diameter + 1 = 4 of them) hear each other again; 800 ms rounds and a
        # 700 ms timeout (the linger's bound) leave room for a host that pauses
        .add(parse_flag("link-down", "link=0:1,from_s=0.2,until_s=1.7"))
        .run()
    )
    assert s.status == "ok" and s["options"]["lease_ms"] == 1000
    for rid, other in (("0", "1"), ("1", "0")):
        records = [json.loads(x) for x in Path(s.robots[rid]["log"]).read_text().splitlines()]
        dead = [
            r["round"]
            for r in records
            if r.get("type") in ("round", "agree") and other in r["dead"]
        ]
        revived = [r for r in records if r.get("type") == "revived" and r["robot"] == other]
        assert dead and revived, (rid, dead, revived)  # zenoh's lease closed the link
        later = [
            r["round"]
            for r in records
            if r.get("type") in ("round", "agree")
            and r["round"] > revived[0]["round"]
            and other in r["heard"]
        ]
        assert later, f"robot {rid} never heard {other} again"
        assert other not in s.robots[rid]["dead_neighbors"]  # alive at the end
    assert_clean(s["network"]["tag"])


def test_a_network_fault_run_gets_the_measured_lease_unless_one_is_given(tmp_path: Path) -> None:
    if WHY_RELAY is not None:
        pytest.skip(f"no relay here: {WHY_RELAY}")
    t = Team(ring(4), runs_dir=tmp_path, netns=True).add(parse_flag("link-loss", "link=*,p=1%"))
    assert t.plan().options.lease_ms == NETWORK_FAULT_LEASE_MS
    t = Team(ring(4), runs_dir=tmp_path, netns=True)
    assert t.plan().options.lease_ms == 1000  # no network fault: the usual default
    t = Team(ring(4), runs_dir=tmp_path, netns=True, lease_ms=1500)
    t.add(parse_flag("link-loss", "link=*,p=1%"))
    assert t.plan().options.lease_ms == 1500


@needs_netns
@pytest.mark.slow
def test_a_100_robot_netns_team_completes_past_the_kernels_neighbour_table_limit(
    team: TeamFactory,
) -> None:
    """With dynamic neighbour entries this team overflowed the kernel's one table (1,024
    entries for every namespace together): 22 robots never saw a neighbour. About 15 s."""
    topo = random_geometric(100, 0.18, seed=3, max_tries=10_000)
    assert len(topo.links) > 400  # 800+ link ends, and the hub: past 1,024 entries
    s = team(topo, picture=False, netns=True, ready_timeout_s=WAIT_S).run()
    assert s.ok, s["status"]
    assert sum(r["missing"] for r in s.robots.values()) == 0
    assert_clean(s["network"]["tag"])


@needs_netns
def test_a_network_that_cannot_be_made_is_one_line_exit_2_and_leaves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    from orchestrator.__main__ import main

    before = set(our_namespaces())
    monkeypatch.setattr(Layout, "hub_batch", lambda self: "link add br0 type no-such-kind\n")
    topo = str(REPO / "topologies/ring10.json")
    code = main(["run", topo, "--netns", "--runs-dir", str(tmp_path), "--no-picture", "--json"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert err[-1].startswith("orchestrator: error: --netns: ip -n gl2-") and "batch" in err[-1]
    assert set(our_namespaces()) == before  # what was made before the failure is gone
    mine = [
        m for m in netns.MARKERS.glob("*.json") if json.loads(m.read_text())["pid"] == os.getpid()
    ]
    assert mine == []  # nor its marker


@needs_netns
def test_a_netns_run_sweeps_what_a_dead_run_left_and_spares_a_live_ones(team: TeamFactory) -> None:
    dead, live = "d0d0d0", "a1a1a1"
    subprocess.run(["ip", "netns", "add", f"gl2-{dead}-0"], check=True)
    subprocess.run(["ip", "netns", "add", f"gl2-{live}-0"], check=True)
    netns.MARKERS.mkdir(parents=True, exist_ok=True)
    gone_pid = (
        2**22 + 1
    )  # past the kernel's largest pid (pid_max is at most 2**22): no such process
    (netns.MARKERS / f"{dead}.json").write_text(json.dumps({"pid": gone_pid}))
    netns.write_marker(live, "live-run")  # owned by this (live) process
    try:
        s = team(ring(4), picture=False, netns=True).run()
        assert s.ok
        assert our_namespaces(dead) == [] and not (netns.MARKERS / f"{dead}.json").exists()
        assert our_namespaces(live) == [f"gl2-{live}-0"]  # its owner is alive: kept
    finally:
        netns.delete([f"gl2-{dead}-0", f"gl2-{live}-0"])
        for tag in (dead, live):
            (netns.MARKERS / f"{tag}.json").unlink(missing_ok=True)


@needs_relay
def test_dry_run_shows_the_network_and_each_link_fault_with_its_mechanism(tmp_path: Path) -> None:
    scenario = tmp_path / "net.json"
    scenario.write_text(
        json.dumps({"faults": [{"kind": "link-rate", "link": [0, 1], "rate": "1mbit"}]})
    )
    before = set(our_namespaces())
    done = subprocess.run(
        [
            sys.executable, "-m", "orchestrator", "run", str(REPO / "topologies/ring10.json"),
            "--netns", "--dry-run", "--period-ms", "100", "--scenario", str(scenario),
            "--link-down", "link=2:3,from=1,until=3", "--link-loss", "link=*,p=5%,from_s=1",
        ],
        cwd=REPO, capture_output=True, text=True, timeout=WAIT_S,
    )  # fmt: skip
    assert done.returncode == 0, done.stderr
    out = done.stdout
    assert "network: one namespace per robot" in out and "10 through the relay" in out
    assert "tbf qdisc (rate 1mbit) on both ends of 1 link" in out
    assert "ip link set down on both ends of 1 link, up again after" in out
    assert "the relay loses IP packets with p = 0.05 on 10 links" in out
    agents = [line for line in out.splitlines() if line.startswith("  ") and "agent --id" in line]
    assert len(agents) == 10 and all("ip netns exec gl2-" in line for line in agents)
    assert "127.0.0.1" not in "\n".join(agents)
    assert set(our_namespaces()) <= before  # a dry run makes nothing


@needs_netns
def test_a_hub_network_taken_after_planning_stops_the_run_cleanly(team: TeamFactory) -> None:
    t = team(ring(4), picture=False, netns=True)
    plan = t.plan()
    x = plan.layout.hub_octet
    dummy = f"gl2t{os.getpid() % 100000}"
    # a veth pair (this kernel has no dummy devices) holding an address in 10.X
    subprocess.run(
        ["ip", "link", "add", dummy, "type", "veth", "peer", "name", dummy + "p"], check=True
    )
    try:
        subprocess.run(["ip", "addr", "add", f"10.{x}.0.1/16", "dev", dummy], check=True)
        from orchestrator.runner import TeamRun

        run = TeamRun(plan)
        with pytest.raises(netns.NetnsError, match=f"10.{x}.0.0/16 was taken"):
            run.run()
        assert_clean(plan.layout.tag)
    finally:
        subprocess.run(["ip", "link", "del", dummy], check=True)


def test_the_probe_names_the_step_that_fails_here(monkeypatch: pytest.MonkeyPatch) -> None:
    """A root without veth (or namespaces, or bridges) gets one line naming what failed."""
    calls: list[list[str]] = []

    def fake_run(cmd: list[str], **kw: object) -> subprocess.CompletedProcess:
        calls.append(cmd)
        bad = "veth" in cmd
        return subprocess.CompletedProcess(cmd, 2 if bad else 0, "", "Unknown device type.")

    monkeypatch.setattr(netns, "_PROBED", {})
    monkeypatch.setattr(os, "geteuid", lambda: 0)
    monkeypatch.setattr(netns.shutil, "which", lambda name: f"/usr/sbin/{name}")
    monkeypatch.setattr(netns.subprocess, "run", fake_run)
    assert netns.unavailable() == (
        "--netns: 'ip link add name pa type veth peer name pb' fails here (Unknown device type.)"
    )
    assert calls[-1][:3] == ["ip", "netns", "del"]  # the probe namespace is removed
    assert not any("bridge" in c for c in calls)  # it stops at the first failure


@needs_netns
@pytest.mark.slow
def test_a_moving_team_runs_on_its_union_links_and_a_link_down_acts_where_it_is_linked(
    team: TeamFactory, tmp_path: Path
) -> None:
    """pass5 moving (tests/orchestrator/fixtures/pass5-slow.csv) in namespaces: the network
    has one link per pair linked in some round, every robot's neighbours of every round are
    the world's and heard, but where a link-down is on a link of that round (a-e): there
    both ends miss each other in exactly those rounds; a link-down on a link of no round
    then (a-b) costs nothing; the flood ends exact on the last graph."""
    # pass5-slow.csv at half its speed again, at 1200 ms rounds: each round's graph is the one
    # of pass5-slow.csv at 600 ms, and a round has room for a host that pauses (at 600 ms with
    # a 400 ms round timeout, a 300 ms pause of the whole machine made two robots miss a state)
    period, rounds = 1200.0, 16
    slow = tmp_path / "pass5-slower.csv"
    rows = (Path(__file__).resolve().parent / "fixtures" / "pass5-slow.csv").read_text()
    slow.write_text(
        "".join(
            ln if ln.startswith(("#", "t,")) or not ln.strip() else _twice_the_time(ln)
            for ln in rows.splitlines(keepends=True)
        )
    )
    topo = load_topology(TEAM)
    assert topo.range is not None
    tl = timeline(read_trajectory(slow, topo.ids), topo.ids, topo.range, period / 1e3, rounds)
    a_e = [t for t in range(rounds) if "e" in neighbours(tl, "a", t)]
    assert 5 in a_e and 6 in a_e and not any("b" in neighbours(tl, "a", t) for t in (5, 6, 7))
    s = (
        team(
            TEAM,
            picture=False,
            netns=True,
            estimator="flood",
            weights=AUTO,
            rounds=rounds,
            period_ms=period,
            round_timeout_ms=800,
        )  # fmt: skip
        .add(parse_flag("link-down", "link=a:e,from=5,until=7"))
        .add(parse_flag("link-down", "link=a:b,from=5,until=8"))
        .move(motion="trajectory", trajectory=slow)
        .run()
    )
    assert s.status == "ok", s.to_dict()
    net = s["network"]
    union = {frozenset(lk) for links in tl.links for lk in links}
    assert {frozenset(x["ends"]) for x in net["links"]} == union and len(union) == 7
    down = {("a", "e", t) for t in (5, 6)} | {("e", "a", t) for t in (5, 6)}
    for rid, records in rounds_of(s.to_dict()).items():
        for rec in records:
            t, want = rec["round"], neighbours(tl, rid, rec["round"])
            assert rec["neighbors"] == want, (rid, rec)
            unheard = {(rid, n, t) for n in want if n not in rec["heard"]}
            assert unheard == {x for x in down if x[0] == rid and x[2] == t}, (rid, rec)
    credits = [[e for e in f["fired"] if "unheard" in e][0]["unheard"] for f in s["faults"]]
    assert credits == [4, 0]
    truth = exact(tl.ids, tl.links[-1])
    assert all(s.robots[r]["estimate"] == pytest.approx(truth, abs=1e-9) for r in tl.ids)
    assert_clean(net["tag"])


def _twice_the_time(row: str) -> str:
    """A trajectory row ``t,robot,x,y`` at 2 t."""
    t, rest = row.split(",", 1)
    return f"{2 * float(t):g},{rest}"
