"""CPU one Zenoh message costs each side, and the round-time floor that puts on a team.

    .venv/bin/python benchmarks/zenoh_msg_cpu.py [--messages 3000] [--repeats 3]
                                                 [--topology topologies/rgg10.json]
                                                 [--security tls|tcp]

Two real processes on loopback (a free port, multicast scouting off; mutual TLS as the
agents' links unless ``--security tcp``): one publishes
``--messages`` state-sized payloads (the agent's wire size at hidden size 100) at one every
``--gap-us``; the other receives them in one of four ways:

- ``agent``: the agent's way (agent/runtime.py): a reader thread takes samples from a
  bounded zenoh channel (``FifoChannel(16)``) and hands them to the main thread through a
  ``queue.Queue``;
- ``callback``: a Python callback, which zenoh runs in a Python thread of its own fed by a
  256-sample channel (the agent's way until session 9);
- ``direct``: the same callback run in zenoh's receive thread (``indirect=False``);
- ``channel``: zenoh's FIFO channel read on the main thread (``subscriber.recv()``).

Each side reports its process CPU time (all threads, Zenoh's included) per message.

A round of a team costs every robot one put and one receive per neighbour, so with the
medians measured here a round cannot take less than
``(robots * put + links * 2 * receive) / cores`` of CPU time on this machine, whatever the
agent's own Python does. The script prints that floor for ``--topology``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

CHILD = r"""
import json, queue, sys, threading, time
import zenoh
role, mode, endpoint, n, gap, size, tls = sys.argv[1:8]
n, gap, size = int(n), int(gap) / 1e6, int(size)
conf = zenoh.Config()
conf.insert_json5("scouting/multicast/enabled", "false")
if tls != "-":  # mutual TLS, as the agents' links (agent/security.py)
    from agent.security import tls_settings
    for key, value in tls_settings(*json.loads(tls)):
        conf.insert_json5(key, json.dumps(value))
conf.insert_json5("listen/endpoints" if role == "pub" else "connect/endpoints",
                  json.dumps([endpoint]))
if role == "sub":
    conf.insert_json5("listen/endpoints", "[]")
with zenoh.open(conf) as s:
    if role == "pub":
        pub = s.declare_publisher("bench/msg")
        while not pub.matching_status.matching:
            time.sleep(0.01)
        time.sleep(0.2)
        payload, c0 = bytes(size), time.process_time()
        for _ in range(n):
            pub.put(payload)
            time.sleep(gap)
        print(json.dumps({"cpu_us": 1e6 * (time.process_time() - c0) / n}), flush=True)
        sys.stdin.read()  # stay until the receiver is done
    else:
        got = 0
        if mode == "channel":
            sub = s.declare_subscriber("bench/msg")
            print("ready", flush=True)
            bytes(sub.recv().payload)
            c0, got = time.process_time(), 1
            while got < n:
                bytes(sub.recv().payload)
                got += 1
        else:  # the sample reaches the main thread through a queue.Queue
            q = queue.Queue()
            if mode == "agent":  # agent/runtime.py: a reader thread on a bounded channel
                from agent.link import STATE_CHANNEL
                sub = s.declare_subscriber("bench/msg", zenoh.handlers.FifoChannel(STATE_CHANNEL))
                def read(channel=sub.handler):
                    while True:
                        try:
                            smp = channel.recv()
                        except Exception:
                            return
                        q.put(smp.payload.to_bytes())
                threading.Thread(target=read, daemon=True).start()
            else:  # callback: zenoh's own callback thread; direct: its receive thread
                cb = zenoh.handlers.Callback(lambda smp: q.put(bytes(smp.payload)),
                                             indirect=mode == "callback")
                sub = s.declare_subscriber("bench/msg", cb)
            print("ready", flush=True)
            q.get()
            c0, got = time.process_time(), 1
            while got < n:
                try:
                    q.get(timeout=5)
                except queue.Empty:
                    break
                got += 1
        print(json.dumps({"cpu_us": 1e6 * (time.process_time() - c0) / got, "got": got}),
              flush=True)
"""


def one(
    mode: str, ns: argparse.Namespace, size: int, tls: dict[str, list[str]] | None
) -> tuple[float, float, int]:
    """Publisher CPU/message, receiver CPU/message and messages received, for one pair."""
    from orchestrator.ports import PortPool

    pool = PortPool()
    port = pool.reserve()
    pool.release(port)
    endpoint = f"{'tls' if tls else 'tcp'}/127.0.0.1:{port}"
    args = [str(ns.messages), str(ns.gap_us), str(size)]
    cmd = [sys.executable, "-c", CHILD]
    files = {r: "-" if tls is None else json.dumps(tls[r]) for r in ("pub", "sub")}
    pub = subprocess.Popen(
        [*cmd, "pub", "-", endpoint, *args, files["pub"]],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    sub = None
    try:
        time.sleep(0.3)  # the publisher listens; the receiver dials it (with retries)
        sub = subprocess.Popen(
            [*cmd, "sub", mode, endpoint, *args, files["sub"]], stdout=subprocess.PIPE, text=True
        )
        assert sub.stdout is not None and pub.stdout is not None and pub.stdin is not None
        sub.stdout.readline()  # "ready"
        recv = json.loads(sub.stdout.readline())
        put = json.loads(pub.stdout.readline())
        pub.stdin.close()
        return put["cpu_us"], recv["cpu_us"], int(recv["got"])
    finally:
        for proc in (sub, pub):
            if proc is not None and proc.poll() is None:
                proc.kill()
            if proc is not None:
                proc.wait(timeout=10)


def credentials_for(security: str) -> dict[str, list[str]] | None:
    """A throwaway CA and one certificate for each side (TLS), or None (plain tcp)."""
    if security != "tls":
        return None
    import tempfile

    from orchestrator import credentials

    creds = credentials.make(tempfile.mkdtemp(prefix="msg-cpu-"), ["pub", "sub"])
    return {
        r: [str(creds.ca), str(creds.robot(r).cert), str(creds.robot(r).key)]
        for r in ("pub", "sub")
    }


def payload_size() -> int:
    """The agent's wire size of one state at hidden size 100."""
    import numpy as np

    from agent import wire

    return len(wire.encode(wire.State("run", "r0", 0, np.zeros(100, np.float32))))


def floor_ms(robots: int, links: int, put_us: float, recv_us: float) -> float:
    """The round-time floor: every robot's put and every link's two receives on the cores."""
    return (robots * put_us + 2 * links * recv_us) / (os.cpu_count() or 1) / 1e3


def measure(
    security: str, mode: str = "agent", messages: int = 3000, gap_us: int = 500, repeats: int = 3
) -> tuple[float, float]:
    """Median put and receive CPU per message (us) over ``repeats`` pairs (for bench_team)."""
    ns = argparse.Namespace(messages=messages, gap_us=gap_us)
    size, tls = payload_size(), credentials_for(security)
    rows = [one(mode, ns, size, tls) for _ in range(repeats)]
    return statistics.median(r[0] for r in rows), statistics.median(r[1] for r in rows)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--messages", type=int, default=3000)
    p.add_argument("--gap-us", type=int, default=500, help="publisher pause between puts")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--topology", default="topologies/rgg10.json")
    p.add_argument(
        "--security",
        choices=("tls", "tcp"),
        default="tls",
        help="the link: mutual TLS (the agents' default) or plain tcp",
    )
    ns = p.parse_args()

    from orchestrator.formats import load_topology

    size = payload_size()
    print(f"payload {size} bytes (one state at hidden size 100), {ns.messages} messages per run")
    modes = ("agent", "callback", "direct", "channel")
    results: dict[str, list[tuple[float, float, int]]] = {m: [] for m in modes}
    tls = credentials_for(ns.security)
    print(f"links: {'mutual TLS' if tls else 'plain tcp'}")
    for rep in range(ns.repeats):
        for mode in results:
            put, recv, got = one(mode, ns, size, tls)
            results[mode].append((put, recv, got))
            print(
                f"  {rep} {mode:8s}: put {put:6.1f} us, receive {recv:6.1f} us CPU/message,"
                f" got {got}"
            )
    top = load_topology(ns.topology)
    robots, links, cores = len(top.robots), len(top.links), os.cpu_count() or 1
    for mode, rows in results.items():
        put = statistics.median(r[0] for r in rows)
        recv = statistics.median(r[1] for r in rows)
        floor = floor_ms(robots, links, put, recv)
        print(
            f"{mode:8s}: median put {put:.1f} us, receive {recv:.1f} us; {ns.topology}"
            f" ({robots} robots, {links} links, {cores} cores): a round needs >= {floor:.2f} ms"
        )


if __name__ == "__main__":
    main()
