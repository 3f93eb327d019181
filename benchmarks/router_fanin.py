"""The router's ACL at team sizes past this machine: ``python benchmarks/router_fanin.py
[--sizes 250 1000 10000] [--puts 2000]``.

For each size N: the router's ACL for N robots (agent/security.py `router_acl`): build time,
JSON size, the router's open with it (mutual TLS, the run's settings: orchestrator/control.py
`router_config`) and the orchestrator process's RSS growth; then two real clients of that
router (robots 0 and 1, their own certificates): the time per `progress` put from robot 0
to the router's subscriber through the ACL (``--puts`` of them, blocking), and how many of
robot 1's three tokens (alive, ready, done) the router forwards to robot 0 (a client with no
ACL of its own, so it counts what reaches it; a real robot drops them at its ingress, but
they travel: with N robots each sends 3 tokens to N - 1 others through the router).
"""

from __future__ import annotations

import argparse
import json
import resource
import tempfile
import threading
import time
from pathlib import Path

import zenoh

from agent import keys, wire
from agent.security import router_acl, tls_settings
from agent.transport import SHARED_MEMORY
from orchestrator import credentials
from orchestrator.control import Control
from orchestrator.ports import PortPool

RUN = "fanin"


def client(router: str, creds: credentials.RunCredentials, rid: str) -> zenoh.Session:
    conf = zenoh.Config()
    c = creds.robot(rid)
    settings = [
        ("mode", "client"), ("connect/endpoints", [router]), ("scouting/multicast/enabled", False),
        ("transport/shared_memory/enabled", SHARED_MEMORY),
        *tls_settings(str(creds.ca), str(c.cert), str(c.key)),
    ]  # fmt: skip
    for key, value in settings:
        conf.insert_json5(key, json.dumps(value))
    return zenoh.open(conf)


def rss_mb() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def one_size(n: int, puts: int, work: Path) -> dict:
    ids = [str(k) for k in range(n)]
    t0 = time.perf_counter()
    acl = router_acl(RUN, ids)
    build = time.perf_counter() - t0
    size = len(json.dumps(acl))
    creds = credentials.make(work / f"c{n}", ["0", "1"])
    o = creds.orchestrator
    with PortPool() as pool:
        port = pool.reserve()
        pool.release(port)
    router = f"tls/127.0.0.1:{port}"
    before = rss_mb()
    t0 = time.perf_counter()
    ctl = Control(RUN, router, tls=(str(creds.ca), str(o.cert), str(o.key)), acl=acl,
                  max_sessions=n + 64).open()  # fmt: skip
    opened = time.perf_counter() - t0
    grown = rss_mb() - before
    try:
        a, b = client(router, creds, "0"), client(router, creds, "1")
        seen: list[str] = []
        got = threading.Event()
        sub = a.liveliness().declare_subscriber(
            keys.everything(RUN), lambda s: seen.append(str(s.key_expr)), history=True
        )
        tokens = [
            b.liveliness().declare_token(k(RUN, "1")) for k in (keys.alive, keys.ready, keys.done)
        ]
        time.sleep(1.0)  # what the router forwards arrives within milliseconds
        pub = a.declare_publisher(
            keys.progress(RUN, "0"), congestion_control=zenoh.CongestionControl.BLOCK
        )
        deadline = time.monotonic() + 10
        while "0" not in ctl.snapshot().progress and time.monotonic() < deadline:
            pub.put(wire.encode(wire.Progress(RUN, "0", 0)))
            time.sleep(0.01)
        t0 = time.perf_counter()
        for r in range(1, puts + 1):
            pub.put(wire.encode(wire.Progress(RUN, "0", r)))
        while ctl.snapshot().progress.get("0") != puts and time.monotonic() < deadline + 30:
            ctl.wait_changed(0.01)
        per_put = (time.perf_counter() - t0) / puts * 1e6
        got.set()
        forwarded = sum(1 for k in seen if k.endswith("/1"))
        for t in tokens:
            t.undeclare()
        sub.undeclare()
        a.close()
        b.close()
    finally:
        ctl.close()
    return {"n": n, "build_s": build, "kb": size / 1024, "open_s": opened, "rss_mb": grown,
            "us_per_put": per_put, "forwarded": forwarded}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[250, 1000, 10000])
    ap.add_argument("--puts", type=int, default=2000)
    args = ap.parse_args()
    print(f"{'robots':>7} {'ACL build s':>11} {'ACL KB':>8} {'router open s':>13} "
          f"{'router RSS +MB':>14} {'us/put':>7} {'tokens of robot 1 at robot 0':>28}")  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        for n in args.sizes:
            r = one_size(n, args.puts, Path(tmp))
            print(f"{r['n']:>7} {r['build_s']:>11.3f} {r['kb']:>8.0f} {r['open_s']:>13.2f} "
                  f"{r['rss_mb']:>14.1f} {r['us_per_put']:>7.1f} {r['forwarded']:>28}",
                  flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
