"""Free loopback TCP ports for the router and the agents, held until just before use.

Ports are taken below the kernel's ephemeral range (where outgoing connections get their
source ports), so an agent dialling out cannot take a port reserved for another agent's
listener; each reservation is a bound socket, released right before its user binds it.
"""

from __future__ import annotations

import random
import socket

_FLOOR = 20000


def ephemeral_range() -> tuple[int, int]:
    """The kernel's ephemeral port range (defaults to Linux's 32768-60999)."""
    try:
        with open("/proc/sys/net/ipv4/ip_local_port_range") as fh:
            lo, hi = (int(x) for x in fh.read().split())
        return lo, hi
    except (OSError, ValueError):
        return 32768, 60999


class PortPool:
    """Reserves distinct free ports on 127.0.0.1 by binding them; `release` frees one."""

    def __init__(self, host: str = "127.0.0.1", rng: random.Random | None = None) -> None:
        self.host = host
        self._held: dict[int, socket.socket] = {}
        self._rng = rng or random.Random()
        lo, _ = ephemeral_range()
        self._lo, self._hi = (_FLOOR, lo - 1) if lo - 1 - _FLOOR >= 2000 else (1024, lo - 1)
        self._next = self._rng.randint(self._lo, self._hi)

    def reserve(self) -> int:
        """A port nobody listens on, held by this pool until `release`."""
        span = self._hi - self._lo + 1
        for _ in range(span):
            port = self._next
            self._next = self._lo + (self._next - self._lo + 1) % span
            if port in self._held:
                continue
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            try:
                sock.bind((self.host, port))
            except OSError:
                sock.close()
                continue
            self._held[port] = sock
            return port
        return self._ephemeral()

    def _ephemeral(self) -> int:
        sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        sock.bind((self.host, 0))
        port = int(sock.getsockname()[1])
        self._held[port] = sock
        return port

    def release(self, port: int) -> None:
        sock = self._held.pop(port, None)
        if sock is not None:
            sock.close()

    def close(self) -> None:
        for port in list(self._held):
            self.release(port)

    def __enter__(self) -> PortPool:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
