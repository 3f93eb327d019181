"""Network namespaces as hosts, for the tests and benchmarks of ``--hosts`` (root).

    lab = Lab(4, tag="t1")          # lab-t1-o (the orchestrator's host) and lab-t1-h0..h3
    lab.create()                    # one bridge in lab-t1-o, a veth to each host
    lab.write_hosts_file(path, router_port=17448, python=sys.executable, folder=tmp)
    ... ip netns exec lab-t1-o orchestrator run TEAM --hosts path ...
    lab.remove()                    # SIGKILL by PID whatever runs inside, then the namespaces

The orchestrator's host has 192.0.2.1 on the bridge; host k has 192.0.2.(10 + k) (TEST-NET-1,
RFC 5737: no real host). Each namespace has its own loopback and nothing else; every host
reaches every other and the orchestrator's host through the bridge, as machines on one LAN.
A host holds many robots (unlike --netns, one namespace per robot). Names start with
``lab-``, never with --netns's own prefix, so `orchestrator cleanup` leaves them alone.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
from pathlib import Path

from orchestrator.netns.network import ip, namespaces

ORCH = "192.0.2.1"


class Lab:
    """``hosts`` namespaces as hosts and one for the orchestrator (module docstring)."""

    def __init__(self, hosts: int, tag: str) -> None:
        self.tag, self.count = tag, hosts
        self.orch = f"lab-{tag}-o"
        self.hosts = [f"lab-{tag}-h{k}" for k in range(hosts)]

    @staticmethod
    def address(k: int) -> str:
        return f"192.0.2.{10 + k}"

    def create(self) -> None:
        ip("netns", "add", self.orch)
        ip("link", "set", "lo", "up", netns=self.orch)
        ip("link", "add", "br0", "type", "bridge", netns=self.orch)
        ip("addr", "add", f"{ORCH}/24", "dev", "br0", netns=self.orch)
        ip("link", "set", "br0", "up", netns=self.orch)
        for k, ns in enumerate(self.hosts):
            ip("netns", "add", ns)
            ip("link", "set", "lo", "up", netns=ns)
            ip("link", "add", f"v{k}o", "netns", self.orch, "type", "veth", "peer", "name",
               f"v{k}h", "netns", ns)  # fmt: skip
            ip("link", "set", f"v{k}o", "master", "br0", netns=self.orch)
            ip("link", "set", f"v{k}o", "up", netns=self.orch)
            ip("addr", "add", f"{self.address(k)}/24", "dev", f"v{k}h", netns=ns)
            ip("link", "set", f"v{k}h", "up", netns=ns)

    def hosts_file(self, router_port: int, python: str, folder: str | Path) -> dict:
        """A hosts file for this lab: host h<k> is namespace k, started with ip netns exec,
        its worker's folder under ``folder``."""
        return {
            "router": f"tcp/{ORCH}:{router_port}",
            "hosts": [
                {
                    "name": f"h{k}",
                    "address": self.address(k),
                    "python": python,
                    "launch": ["ip", "netns", "exec", ns],
                    "dir": str(folder),
                }
                for k, ns in enumerate(self.hosts)
            ],  # fmt: skip
        }

    def write_hosts_file(
        self, path: str | Path, router_port: int, python: str, folder: str | Path
    ) -> Path:
        Path(path).write_text(json.dumps(self.hosts_file(router_port, python, folder), indent=1))
        return Path(path)

    def pids(self) -> list[int]:
        """PIDs of every process inside the lab's namespaces."""
        found = []
        for ns in [self.orch, *self.hosts]:
            done = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True)
            found += [int(p) for p in done.stdout.split() if p.isdigit()]
        return found

    def remove(self) -> None:
        """SIGKILL (by PID) whatever runs in the namespaces, then delete them."""
        for pid in self.pids():
            try:
                os.kill(pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
        for ns in [self.orch, *self.hosts]:
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)

    def left(self) -> list[str]:
        """The lab's namespaces that still exist."""
        return sorted(set(namespaces()) & {self.orch, *self.hosts})
