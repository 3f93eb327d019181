"""Trust (issue 12): per-run credentials, mutual TLS on every link, and an ACL under which a
robot speaks only as itself; real processes, real attackers on loopback."""

from __future__ import annotations

import json
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import zenoh
from conftest import WAIT_S

from agent import keys, wire
from agent.model import NumpyGNN
from agent.security import robot_acl, router_acl, tls_settings
from agent.simulate import Heard, gnn_readouts
from agent.weights import load_weights
from orchestrator import credentials
from orchestrator.generate import ring
from orchestrator.results import report
from orchestrator.testing import TeamFactory, poll_for


def test_credentials_name_their_holder_and_keep_private_keys_private(tmp_path: Path) -> None:
    from cryptography import x509
    from cryptography.hazmat.primitives.asymmetric import ec
    from cryptography.x509.oid import NameOID

    creds = credentials.make(tmp_path / "c", ["0", "1"], {"1": ["10.0.0.7"]}, valid_s=600)
    ca = x509.load_pem_x509_certificate(creds.ca.read_bytes())
    for rid, extra in (("0", []), ("1", ["10.0.0.7"])):
        c = creds.robot(rid)
        cert = x509.load_pem_x509_certificate(c.cert.read_bytes())
        cn = cert.subject.get_attributes_for_oid(NameOID.COMMON_NAME)[0].value
        assert cn == f"robot-{rid}"
        ca.public_key().verify(  # signed by the run's CA (raises if not)
            cert.signature, cert.tbs_certificate_bytes, ec.ECDSA(cert.signature_hash_algorithm)
        )
        san = cert.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
        names = [str(v) for v in san.get_values_for_type(x509.IPAddress)]
        names += san.get_values_for_type(x509.DNSName)
        assert sorted(names) == sorted(["127.0.0.1", "localhost", *extra])
        life = cert.not_valid_after_utc - cert.not_valid_before_utc
        assert life.total_seconds() == pytest.approx(660, abs=5)
        assert stat.S_IMODE(c.key.stat().st_mode) == 0o600
    assert not list(creds.root.rglob("ca.key")) and len(creds.keys()) == 3  # no CA key on disk
    assert credentials.remove_keys(creds) == 3 and creds.keys() == []


def test_the_acls_name_only_the_robots_that_may_speak() -> None:
    acl = robot_acl("r1", "2", ["1", "3"])
    assert acl["default_permission"] == "deny"
    own = {tuple(r["key_exprs"]) for r in acl["rules"] if r["id"].startswith("own-")}
    assert own == {
        tuple(f"gnnl2/r1/{k}/{j}" for k in ("state", "alive", "ready", "done")) for j in ("1", "3")
    }
    cns = {cn for s in acl["subjects"] for cn in s["cert_common_names"]}
    assert cns == {"robot-1", "robot-3", "orchestrator"}  # not robot-5: not a neighbour
    router = router_acl("r1", ["0", "1"])
    out = [r for r in router["rules"] if "egress" in r["flows"]]
    assert out and all("put" not in r["messages"] for r in out)  # the router forwards no put


def _session(mode: str, endpoint: str, tls: tuple[str, str, str] | None) -> zenoh.Session:
    conf = zenoh.Config()
    settings: list[tuple[str, object]] = [
        ("mode", mode),
        ("connect/endpoints", [endpoint]),
        ("listen/endpoints", []),
        ("scouting/multicast/enabled", False),
    ]
    if tls is not None:
        settings += tls_settings(*tls)
    for key, value in settings:
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


class Attack:
    """Forged states of robot 3 (h = 10 everywhere, every round), forged ``start`` token and
    ``alive`` and ``ready`` tokens of robot 4 (which a fault kills), and a subscriber that
    records whose states it can read, from one attacker session."""

    def __init__(self, session: zenoh.Session, run_id: str, hidden: int, steps: int) -> None:
        self.session, self.run_id = session, run_id
        self.read: set[str] = set()  # the robots whose states it read
        self.forged = [
            wire.encode(wire.State(run_id, "3", t, np.full(hidden, 10.0))) for t in range(steps)
        ]
        self.sub = session.declare_subscriber(
            keys.all_of(run_id, "state"), self._count, allowed_origin=zenoh.Locality.REMOTE
        )
        live = session.liveliness()
        self.tokens = [
            live.declare_token(keys.start(run_id)),
            live.declare_token(keys.alive(run_id, "4")),
            live.declare_token(keys.ready(run_id, "4")),
        ]
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._flood, daemon=True)

    def _count(self, sample: zenoh.Sample) -> None:
        parsed = keys.parse(self.run_id, str(sample.key_expr))
        self.read.add(parsed[1] if parsed else "?")

    def _flood(self) -> None:
        while not self.stop.is_set():
            for payload in self.forged:
                self.session.put(keys.state(self.run_id, "3"), payload)
            time.sleep(0.01)  # pace the flood; the loop ends on the stop event


def _went(run, ids) -> list[str]:
    """The robots whose log holds a ``go`` record (their rounds started)."""
    return [
        rid
        for rid in ids
        if any('"type":"go"' in ln for ln in run.dir.robot_log(rid).read_text().splitlines())
    ]


def _attacked_run(
    team: TeamFactory,
    weights: Path,
    insecure: bool,
    foreign: Path | None,
    window: float | None = None,
):
    """A ring(6) team attacked, once ready, by: a client of the router holding robot 5's real
    credentials (stolen), a peer on robot 2's radio link with them, and (secure runs) a peer
    with a certificate of another CA; in secure runs robot 4 is killed at round 1 (and the
    attackers keep its tokens alive). Insecure runs are the control: the forged start token
    starts every robot, which is waited for; a secure run then watches its robots for
    ``window`` s (the time the control's forged token took) before the orchestrator starts
    them. Returns the summary, the attackers, the robots that went early and the time the
    forged token took to start them all (None when it did not)."""
    topo = ring(6)
    hidden, steps = (lambda c: (c.hidden_size, c.steps))(load_weights(weights).config)
    t = team(topo, picture=False, insecure=insecure).period(600)  # room for a paused host
    if not insecure:
        t.kill(4, at_round=1)
    with t.start() as run:
        assert run.wait_ready()
        stolen = None
        if not insecure:
            creds = run.plan.credentials
            assert creds is not None
            c = creds.robot("5")
            stolen = (str(creds.ca), str(c.cert), str(c.key))
        sessions = [
            _session("client", run.router_endpoint, stolen),
            _session("peer", run.endpoints["2"], stolen),
        ]
        if foreign is not None:
            other = credentials.make(foreign, ["5"], valid_s=600).robot("5")
            sessions.append(
                _session(
                    "peer",
                    run.endpoints["2"],
                    (str(foreign / "ca.pem"), str(other.cert), str(other.key)),
                )
            )
        t0 = time.monotonic()
        attacks = [Attack(s, run.run_id, hidden, steps) for s in sessions]
        for a in attacks:
            a.thread.start()
        took = None
        if insecure:  # the positive control: the forged start token reaches every robot
            poll_for(lambda: len(_went(run, topo.ids)) == len(topo), WAIT_S, 0.01, "all to go")
            took = time.monotonic() - t0
        else:  # the same path, watched as long as it took the control, three times over
            assert window is not None
            deadline = t0 + 3 * window
            while time.monotonic() < deadline and not _went(run, topo.ids):
                time.sleep(0.01)  # deliberate: a fixed window in which nothing may happen
        early = _went(run, topo.ids)
        run.start()
        summary = run.wait()
        for a in attacks:
            a.stop.set()
            a.thread.join(timeout=5)
        for s in sessions:
            s.close()
    return topo, summary, attacks, early, took


@pytest.mark.slow
def test_a_secure_team_shrugs_off_forged_states_tokens_and_eavesdroppers(
    team: TeamFactory, weights4: Path, tmp_path: Path
) -> None:
    # the control first: how long the forged start token takes where it works
    window = _attacked_run(team, weights4, True, None)[4]
    assert window is not None
    topo, summary, attacks, early, _ = _attacked_run(
        team, weights4, False, tmp_path / "other-ca", window
    )
    assert summary.ok and early == []  # the forged start token started no one
    # the forged alive and ready tokens of robot 4 hid nothing: it is dead, and its
    # neighbours counted it dead (not late: they did not wait for a ghost)
    assert summary.lost == ["4"] and summary.robots["4"]["status"] == "killed"
    for rid in ("3", "5"):
        assert summary.robots[rid]["dead_neighbors"] == ["4"]
        assert summary.robots[rid]["late"] == 0
    model = NumpyGNN(load_weights(weights4))
    heard = Heard(topo.ids, topo.adjacency(), killed={"4": 1})
    readouts, _ = gnn_readouts(model, heard, model.config.steps)
    want = model.to_estimate(readouts)  # a clean run with the same kill
    for k, rid in enumerate(topo.ids):
        if rid != "4":
            assert summary.robots[rid]["estimate"] == pytest.approx(want[k], abs=1e-12), rid
    # the router forwards no state, and another CA's certificate opens no link; a stolen
    # credential of robot 5 gives robot 5's rights (gossip takes the peer to 5's neighbours):
    # the states of its neighbours 4 and 0, no other robot's, and it cannot speak as 3
    assert attacks[0].read == set() and attacks[2].read == set()
    assert attacks[1].read <= {"4", "0"}
    assert summary["dropped"] == {}  # nothing forged even reached a robot's decoder
    sec = summary["security"]
    assert sec["tls"] and sec["acl"] and sec["keys_removed"] == 7 and not sec["keys_kept"]
    assert list(Path(sec["credentials"]).rglob("*.key")) == []
    for r in summary.robots.values():
        assert "--tls-cert" in r["command"] and "tls/" in " ".join(r["command"])
        assert "tcp/" not in " ".join(r["command"])


def test_the_same_attack_succeeds_with_insecure(team: TeamFactory, weights4: Path) -> None:
    """The control: without TLS and the ACL the attack is real (it reads every state, and its
    forged states of robot 3 change what 3's neighbours compute)."""
    topo, summary, attacks, early, took = _attacked_run(team, weights4, True, None)
    assert early == list(topo.ids) and took is not None  # the forged start token worked
    want = NumpyGNN(load_weights(weights4)).run_graph(topo.adjacency())
    errors = [abs(summary.robots[rid]["estimate"] - want[k]) for k, rid in enumerate(topo.ids)]
    assert attacks[0].read == set(topo.ids)  # through the router: every robot's states
    assert max(errors) > 1e-3
    assert summary["security"]["tls"] is False
    assert "security: none (--insecure" in report.format_report(summary)


def test_keep_credentials_serves_hand_started_robots(team: TeamFactory, tmp_path: Path) -> None:
    summary = team(ring(4), picture=False, keep_credentials=True).run()
    assert summary.ok and summary["security"]["keys_kept"]
    run_dir = summary["run_dir"]
    res = subprocess.run(
        [sys.executable, "-m", "orchestrator", "credentials", run_dir, "2"],
        capture_output=True, text=True, timeout=WAIT_S,
    )  # fmt: skip
    assert res.returncode == 0, res.stderr
    flags = res.stdout.split()
    assert flags[0] == "--tls-ca" and flags[-1].endswith("robots/2.key")
    assert Path(flags[-1]).exists()
    credentials.remove_keys(credentials.RunCredentials(Path(run_dir) / "credentials"))
    res = subprocess.run(
        [sys.executable, "-m", "orchestrator", "credentials", run_dir, "2"],
        capture_output=True, text=True, timeout=WAIT_S,
    )  # fmt: skip
    assert res.returncode == 2 and "--keep-credentials" in res.stderr
