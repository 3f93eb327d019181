"""The link relay: delay and loss of real packets where the kernel has no netem.

    python -m orchestrator.netns.relay     (started by the orchestrator under --netns)

A link that gets ``link-delay`` or ``link-loss`` is not a veth pair but two tap devices, one
in each robot's namespace, and this process carries every Ethernet frame between them. So
the robots' TCP (and Zenoh on it) sees real loss and real delay: a lost segment is
retransmitted by the kernel's TCP, a delayed one holds the stream, exactly as over a lossy
radio; nothing is dropped at the message level.

Protocol (JSON lines): the first line on stdin is
``{"seed": S, "links": [{"id": J, "a": [NETNS, DEV], "b": [NETNS, DEV]}, ...]}``; the relay
creates the taps (in those namespaces) and answers ``{"event": "ready"}`` on stdout. Every
later line sets one link's impairment, ``{"link": J, "delay_ms": D, "jitter_ms": X, "loss": P}``
(both directions; all zero: a clean link), answered ``{"event": "set", "link": J}``. When
stdin closes it writes ``{"event": "stats", "links": {J: {...}}}`` (frames and bytes carried,
frames lost, frames delayed, per direction ``ab`` and ``ba``) and exits.

What it models: each frame of an IPv4 packet is lost with probability P (a coin from a
generator seeded by (seed, link, direction), so a run repeats its coin sequence; which
packets the coins fall on depends on timing), then held D +- X ms (uniform), never
reordered (a frame leaves no earlier than the one before it on that direction). Frames that
are not IPv4 are delayed but never lost; there are hardly any: every neighbour entry is
permanent (no ARP) and IPv6 is off on the links (orchestrator/netns/network.py). Not modelled:
bandwidth (use ``link-rate``, a tbf qdisc on the tap), corruption, duplication, reordering.
"""

from __future__ import annotations

import fcntl
import heapq
import json
import os
import random
import select
import struct
import sys
import time
from typing import Any

TUNSETIFF = 0x400454CA
IFF_TAP = 0x0002
IFF_NO_PI = 0x1000
ETH_IPV4 = b"\x08\x00"


def open_tap(netns: str, dev: str) -> int:
    """Create tap ``dev`` in namespace ``netns``; its descriptor (non-blocking)."""
    from orchestrator.netns.nsenter import inside

    with inside(netns):
        fd = os.open("/dev/net/tun", os.O_RDWR | os.O_NONBLOCK)
        fcntl.ioctl(fd, TUNSETIFF, struct.pack("16sH", dev.encode(), IFF_TAP | IFF_NO_PI))
    return fd


class Direction:
    """One direction of one link: its impairment, its coins, its queue position, its
    counters."""

    def __init__(self, seed: int, link: int, name: str, out_fd: int) -> None:
        self.rng = random.Random(f"gnnl2-relay:{seed}:{link}:{name}")
        self.out = out_fd
        self.delay = self.jitter = self.loss = 0.0  # seconds, seconds, probability
        self.last_release = 0.0
        self.stats = {"frames": 0, "bytes": 0, "lost": 0, "delayed": 0}


class Relay:
    def __init__(self, seed: int, links: list[dict[str, Any]]) -> None:
        self.dirs: dict[int, Direction] = {}  # by the fd frames are read from
        self.links: dict[int, tuple[Direction, Direction]] = {}
        for spec in links:
            j = int(spec["id"])
            fa, fb = open_tap(*spec["a"]), open_tap(*spec["b"])
            ab, ba = Direction(seed, j, "ab", fb), Direction(seed, j, "ba", fa)
            self.dirs[fa], self.dirs[fb] = ab, ba
            self.links[j] = (ab, ba)
        self.queue: list[tuple[float, int, bytes, Direction]] = []
        self._seq = 0

    def set(self, j: int, delay_ms: float, jitter_ms: float, loss: float) -> None:
        for d in self.links[j]:
            d.delay, d.jitter, d.loss = delay_ms / 1e3, jitter_ms / 1e3, loss

    def carry(self, fd: int, now: float) -> None:
        d = self.dirs[fd]
        while True:
            try:
                frame = os.read(fd, 65536)
            except OSError:  # BlockingIOError: nothing more to read now
                return
            if not frame:
                return
            d.stats["frames"] += 1
            d.stats["bytes"] += len(frame)
            if d.loss and frame[12:14] == ETH_IPV4 and d.rng.random() < d.loss:
                d.stats["lost"] += 1
                continue
            if not d.delay and not d.jitter and d.last_release <= now:
                self._write(d, frame)
                continue
            jitter = d.rng.uniform(-d.jitter, d.jitter) if d.jitter else 0.0
            release = max(now + max(0.0, d.delay + jitter), d.last_release)
            d.last_release = release
            d.stats["delayed"] += 1
            self._seq += 1
            heapq.heappush(self.queue, (release, self._seq, frame, d))

    @staticmethod
    def _write(d: Direction, frame: bytes) -> None:
        try:
            os.write(d.out, frame)
        except OSError:  # the device is down or its queue full: the frame is lost there
            pass

    def due(self, now: float) -> float | None:
        """Send what is due; seconds to the next frame (None: nothing queued)."""
        while self.queue and self.queue[0][0] <= now:
            _, _, frame, d = heapq.heappop(self.queue)
            self._write(d, frame)
        return None if not self.queue else max(0.0, self.queue[0][0] - now)

    def stats(self) -> dict[str, Any]:
        return {str(j): {"ab": ab.stats, "ba": ba.stats} for j, (ab, ba) in self.links.items()}


def _say(msg: dict[str, Any]) -> None:
    os.write(1, (json.dumps(msg) + "\n").encode())


def serve() -> int:
    first = sys.stdin.buffer.readline()
    if not first:
        return 0
    spec = json.loads(first)
    relay = Relay(int(spec.get("seed", 0)), list(spec["links"]))
    _say({"event": "ready"})
    buf = b""
    stdin_open = True
    fds = list(relay.dirs)
    while stdin_open:
        now = time.monotonic()
        wait = relay.due(now)
        ready, _, _ = select.select([0, *fds], [], [], 0.2 if wait is None else wait)
        now = time.monotonic()
        for fd in ready:
            if fd != 0:
                relay.carry(fd, now)
                continue
            chunk = os.read(0, 65536)
            if not chunk:
                stdin_open = False
                break
            buf += chunk
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                if line.strip():
                    msg = json.loads(line)
                    relay.set(
                        int(msg["link"]),
                        float(msg.get("delay_ms", 0.0)),
                        float(msg.get("jitter_ms", 0.0)),
                        float(msg.get("loss", 0.0)),
                    )
                    _say({"event": "set", "link": int(msg["link"])})
    _say({"event": "stats", "links": relay.stats()})
    return 0


if __name__ == "__main__":
    sys.exit(serve())


# -- the orchestrator's side ------------------------------------------------------------------


class RelayProcess:
    """The relay as the orchestrator runs it: started under setpriv's parent-death signal
    (gone with the orchestrator), one request line per change, its stats at the end."""

    def __init__(self, links: list[dict[str, Any]], seed: int, output: str | os.PathLike[str]):
        from orchestrator.helper import start_helper

        self.popen = start_helper("orchestrator.netns.relay", output)
        self.stats: dict[str, Any] = {}
        self._send({"seed": seed, "links": links})
        reply = self._read()
        if reply.get("event") != "ready":
            self.close()
            raise RuntimeError(f"the link relay did not start (see {output})")

    def _send(self, msg: dict[str, Any]) -> None:
        assert self.popen.stdin is not None
        self.popen.stdin.write((json.dumps(msg) + "\n").encode())
        self.popen.stdin.flush()

    def _read(self) -> dict[str, Any]:
        assert self.popen.stdout is not None
        line = self.popen.stdout.readline()
        try:
            return dict(json.loads(line)) if line else {}
        except ValueError:
            return {}

    def set(self, link: int, delay_ms: float = 0.0, jitter_ms: float = 0.0, loss: float = 0.0):
        self._send({"link": link, "delay_ms": delay_ms, "jitter_ms": jitter_ms, "loss": loss})
        self._read()

    @property
    def pid(self) -> int:
        return int(self.popen.pid)

    def close(self, timeout: float = 5.0) -> dict[str, Any]:
        """Stop it; its per-link counters (empty if it died)."""
        import subprocess

        if self.popen.poll() is None and self.popen.stdin is not None:
            try:
                self.popen.stdin.close()
                final = self._read()
                if final.get("event") == "stats":
                    self.stats = final.get("links", {})
                self.popen.wait(timeout)
            except (OSError, subprocess.TimeoutExpired):
                self.popen.kill()
                self.popen.wait(timeout)
        return self.stats
