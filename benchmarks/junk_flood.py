"""A robot's memory under a sustained junk flood, against a quiet run (issue 12, point 4).

    python benchmarks/junk_flood.py [--seconds 10] [--repeat 2]

A 6-robot ring runs the classical estimator at a fixed period for about ``--seconds``. In the
flooded runs an attacker floods robot 2, as fast as zenoh takes it, with a battery of junk
(random bytes, the largest payload that is queued, oversized, wrong dimension, NaN, forged
sender, a stranger, another run, and states for rounds far ahead): with ``--insecure`` a
peer on robot 2's radio link (so junk reaches its decoder), and on a secure run a peer
holding robot 1's stolen credentials (a neighbour of robot 2, the only identity whose
messages its ACL lets in). Printed per run: robot 2's peak RSS (the final record's
``max_rss_kb``) and what it dropped, by reason.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import threading
import time
from pathlib import Path

import msgpack
import numpy as np
import zenoh

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

from agent import keys, wire  # noqa: E402
from agent.classical import DIM  # noqa: E402
from agent.security import tls_settings  # noqa: E402
from orchestrator.generate import ring  # noqa: E402
from orchestrator.options import AUTO  # noqa: E402
from orchestrator.team import Team  # noqa: E402


def junk(run_id: str) -> list[tuple[str, bytes]]:
    h = np.full(DIM, 7.0)
    nan = msgpack.packb(
        {"v": wire.WIRE_VERSION, "type": "state", "run": run_id, "from": "1", "round": 1,
         "h": np.full(DIM, np.nan).tobytes()},
        use_bin_type=True,
    )  # fmt: skip
    out = [
        (keys.state(run_id, "1"), os.urandom(64)),
        (keys.state(run_id, "1"), b"\x00" * (wire.MAX_MESSAGE_BYTES + 1)),
        (keys.state(run_id, "1"), os.urandom(wire.MAX_MESSAGE_BYTES)),  # the largest queued
        (keys.state(run_id, "1"), wire.encode(wire.State(run_id, "1", 1, np.ones(DIM + 3)))),
        (keys.state(run_id, "1"), nan),
        (keys.state(run_id, "3"), wire.encode(wire.State(run_id, "1", 1, h))),
        (keys.state(run_id, "9"), wire.encode(wire.State(run_id, "9", 1, h))),
        (keys.state(run_id, "1"), wire.encode(wire.State("other-run", "1", 1, h))),
    ]
    return out


def future(run_id: str, rounds: int) -> list[tuple[str, bytes]]:
    """States of robot 1 for every round of the run: a hostile neighbour's buffered future,
    bounded by the inbox (wire.MAX_AHEAD rounds ahead at most)."""
    h = np.full(DIM, 7.0)
    return [
        (keys.state(run_id, "1"), wire.encode(wire.State(run_id, "1", r, h))) for r in range(rounds)
    ]


def one(seconds: float, flood: bool, insecure: bool, runs: Path) -> dict:
    period = 30.0
    rounds = int(seconds * 1000 / period)
    team = Team(
        ring(6), estimator="classical", weights=AUTO, rounds=rounds, runs_dir=runs,
        picture=False, insecure=insecure, ready_timeout_s=120,
    ).period(period)  # fmt: skip
    stop = threading.Event()
    with team.start() as run:
        assert run.wait_ready()
        session = None
        if flood:
            conf = zenoh.Config()
            settings: list[tuple[str, object]] = [
                ("mode", "peer"),
                ("connect/endpoints", [run.endpoints["2"]]),
                ("listen/endpoints", []),
                ("scouting/multicast/enabled", False),
            ]
            if not insecure:
                creds = run.plan.credentials
                assert creds is not None
                c = creds.robot("1")  # robot 2's neighbour: stolen
                settings += tls_settings(str(creds.ca), str(c.cert), str(c.key))
            for k, v in settings:
                conf.insert_json5(k, json.dumps(v))
            session = zenoh.open(conf)
            battery = junk(run.run_id) + future(run.run_id, rounds)

            def pour() -> None:
                while not stop.is_set():
                    for key, payload in battery:
                        session.put(key, payload)

            threading.Thread(target=pour, daemon=True).start()
        run.start()
        summary = run.wait()
        stop.set()
        if session is not None:
            time.sleep(0.2)
            session.close()
    final = {}
    for line in Path(summary.robots["2"]["log"]).read_text().splitlines():
        rec = json.loads(line)
        if rec.get("type") == "final":
            final = rec
    return {
        "status": summary.status,
        "peak_mb": final.get("max_rss_kb", 0) / 1024,
        "rss_mb": summary.robots["2"]["rss_mb"],
        "dropped": final.get("dropped", {}),
        "rounds": summary.robots["2"]["rounds_completed"],
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--repeat", type=int, default=2)
    ns = p.parse_args()
    with tempfile.TemporaryDirectory(prefix="junk-flood-") as tmp:
        for insecure in (True, False):
            for rep in range(ns.repeat):
                quiet = 0.0
                for flood in (False, True):
                    r = one(ns.seconds, flood, insecure, Path(tmp) / "runs")
                    dropped = sum(r["dropped"].values())
                    growth = f" ({100 * (r['peak_mb'] / quiet - 1):+.1f} %)" if flood else ""
                    quiet = r["peak_mb"]
                    print(
                        f"{'tcp' if insecure else 'tls'} {'flood' if flood else 'quiet'} "
                        f"#{rep}: robot 2 RSS {r['rss_mb']:.1f} MB (largest sample), peak "
                        f"{r['peak_mb']:.1f} MB{growth} (ru_maxrss), {r['rounds']} rounds, "
                        f"{r['status']}, dropped {dropped} {json.dumps(r['dropped'])}",
                        flush=True,
                    )


if __name__ == "__main__":
    main()
