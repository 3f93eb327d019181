"""Bringing a planned team up: its network (--netns), the zygote, the router, the run's
credentials and one agent process per local robot (a part of runner.TeamRun).

    launcher = Launcher(plan, run_dir, supervisor, progress, network)
    t_spawned = launcher.launch()   # then: launcher.control, .endpoints, .commands, ...

The zygote starts first (the fork path): its imports overlap the credentials and the
router's open. Robots with an endpoint in the topology keep it; every other local robot
gets a free loopback port (or, under --netns, its namespace's addresses).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Sequence
from pathlib import Path

from agent.security import router_acl
from orchestrator import bundle, credentials
from orchestrator.control import Control
from orchestrator.hosts import HostRun
from orchestrator.netns import network as netns
from orchestrator.netns.network import Network
from orchestrator.options import AGENT_COMMAND
from orchestrator.plan import Plan
from orchestrator.ports import PortPool
from orchestrator.progress import Progress
from orchestrator.rundir import RunDir
from orchestrator.supervisor import Supervisor, signals_deferred

#: one robot the zygote forks: (id, command, agent flags, output file, namespace)
Forked = tuple[str, Sequence[str], list[str], Path, str | None]


class Launcher:
    """Starts a run's processes and its router session; records what it chose and how long
    the credentials and the network took."""

    def __init__(
        self,
        plan: Plan,
        run_dir: RunDir,
        sup: Supervisor,
        progress: Progress,
        network: Network | None = None,
        hosts: HostRun | None = None,
    ) -> None:
        self.plan, self.dir, self.sup, self.progress = plan, run_dir, sup, progress
        self.network, self.hosts = network, hosts
        self.why: dict[str, str] = {}  # robot -> why it was not started (its host failed)
        self.control: Control | None = None  # set before it opens: `finish` closes it
        self.endpoints: dict[str, str] = {}  # robot id -> the endpoint it listens on
        self.router_endpoint = ""
        self.commands: dict[str, list[str]] = {}  # robot id -> the command that starts it
        self.bundles: dict[str, list[str]] = {}  # remote robot -> its bundle's command
        self.credentials_s: float | None = None
        self.network_s: float | None = None

    def launch(self) -> float:
        """Make the network (--netns), start the zygote (the fork path), open the router,
        then spawn one agent per local robot; the time (monotonic) the last was spawned."""
        if self.network is not None:
            self._make_network(self.network)
        with PortPool() as pool:
            if self.hosts is not None:  # their imports overlap the credentials and router
                self.hosts.start()
            zygote = None
            if self.plan.options.forks and len(self.plan.placement) < len(self.plan.topology):
                zygote = self.sup.start_zygote(self.dir.root / "zygote.out", self.env())
            self.router_endpoint = self._router_endpoint(pool)
            self._open_router()
            if self.hosts is not None:
                self._start_hosts(self.hosts)
            ports = self._local_ports(pool)
            self._spawn(pool, ports, zygote)
        t_spawned = time.monotonic()
        self.progress.milestone(f"spawned {len(self.sup.children)} agents ({self.plan.run_id})")
        for rid in sorted(self.plan.remote):  # always shown: someone has to start them
            where = bundle.path(self.dir.root, rid)
            print(f"start robot {rid} by hand in its bundle {where}: "
                  f"{' '.join(self.bundles[rid])}", file=sys.stderr)  # fmt: skip
        return t_spawned

    def _router_endpoint(self, pool: PortPool) -> str:
        """--router as given, else a free port on loopback (the hub's address under --netns)."""
        if self.plan.options.router is not None:
            return self.plan.endpoint(self.plan.options.router)
        port = pool.reserve()
        host = "127.0.0.1" if self.plan.layout is None else self.plan.layout.router_addr
        endpoint = self.plan.endpoint(f"{host}:{port}")
        pool.release(port)
        return endpoint

    def _open_router(self) -> None:
        """The orchestrator's router session (orchestrator/control.py), with TLS and ACL."""
        tls, acl = self._make_credentials()
        control = Control(
            self.plan.run_id,
            self.router_endpoint,
            lease_ms=int(self.plan.options.lease_ms or 0),
            tls=tls,
            acl=acl,
            max_sessions=len(self.plan.topology) + 64,
        )
        # A Ctrl-C inside the open would leave a session that nothing closes, and its
        # callback threads keep the interpreter from exiting: hold it until `finish`
        # can close the router.
        with signals_deferred():
            self.control = control
            control.open()

    def _local_ports(self, pool: PortPool) -> dict[str, int]:
        """Every robot's endpoint: the topology's, or a reserved loopback port (returned,
        released just before its robot is spawned); none under --netns."""
        ports: dict[str, int] = {}
        for r in self.plan.topology.robots:
            if r.endpoint is not None:
                self.endpoints[r.id] = r.endpoint
            elif self.plan.layout is None and r.id not in self.plan.placement:
                ports[r.id] = pool.reserve()
                self.endpoints[r.id] = self.plan.endpoint(f"127.0.0.1:{ports[r.id]}")
        return ports

    def _spawn(self, pool: PortPool, ports: dict[str, int], zygote: int | None) -> None:
        """Write every robot's command; start each local one (as its own process, or forked
        from the zygote)."""
        forked: list[Forked] = []
        hosted: dict[str, tuple[list[str], dict[str, str]]] = {}
        parent = os.getpid() if zygote is None else zygote  # what the robots watch
        for r in self.plan.topology.robots:
            if r.id in self.plan.placement:  # forked by its host's worker
                if r.id in self.endpoints:
                    flags = self.plan.hosted_flags(
                        r.id, endpoints=self.endpoints, router=self.router_endpoint
                    )
                    self.commands[r.id] = self.plan.command(r.id, flags)
                    hosted[r.id] = (flags, self._hosted_files(r.id))
                continue
            flags = self.agent_flags(r.id, parent)
            self.commands[r.id] = argv = self.plan.command(r.id, flags)
            if r.id in self.plan.remote:  # everything it needs in one folder, to copy
                cfg = self.plan.agent_config(
                    r.id, endpoints=self.endpoints, router=self.router_endpoint, log="-"
                )
                self.bundles[r.id] = bundle.for_run(
                    self.dir.root,
                    r.id,
                    cfg,
                    self.plan.exec_prefix(r.id),
                    self.plan.options.agent_args,
                )
                continue
            if r.id in ports:
                pool.release(ports[r.id])
            out = self.dir.robot_output(r.id)
            if zygote is None:  # the agent's own command sets its handlers first thing
                quiet = self.plan.options.agent_command == AGENT_COMMAND
                self.sup.spawn(r.id, argv, out, env=self.env(), quiet_start=quiet)
                continue
            ns = None if self.plan.layout is None else self.plan.layout.ns(r.id)
            forked.append((r.id, argv, flags, out, ns))
        if self.hosts is not None and hosted:
            deadline = time.monotonic() + self.plan.ready_timeout()
            alive = self.control.seen_alive if self.control is not None else set
            for rid, proc in self.hosts.spawn(hosted, deadline, alive).items():
                self.sup.adopt(rid, self.commands[rid], proc)
        self.sup.spawn_forked(forked)

    def _start_hosts(self, hosts: HostRun) -> None:
        """--hosts: start every host's worker, wait for them to join the router, and give
        each hosted robot a port on its host; a host whose worker never joined has its
        robots' reason in ``why`` (one line on stderr too) and none of them started."""
        assert self.control is not None
        hosts.attach(self.control.session)
        hosts.configure(self.router_endpoint)
        deadline = time.monotonic() + self.plan.ready_timeout()
        failed = hosts.wait_joined(deadline)
        for name, why in failed.items():
            print(f"orchestrator: host {name}: {why}", file=sys.stderr)
        if failed:  # the team cannot get ready: no robot is started
            for rid, name in self.plan.placement.items():
                self.why[rid] = (
                    f"not started: host {name}: {failed[name]}"
                    if (name in failed)
                    else f"not started: host(s) {', '.join(sorted(failed))} never joined"
                )
            return
        joined = set(hosts.launchers)
        for rid, port in hosts.reserve_ports(joined, deadline).items():
            address = hosts.hosts[self.plan.placement[rid]].address
            self.endpoints[rid] = self.plan.endpoint(f"{address}:{port}")
        self.progress.milestone(f"{len(joined)} host(s) joined: {', '.join(sorted(joined))}")

    def _hosted_files(self, rid: str) -> dict[str, str]:
        """The files a hosted robot's worker writes before forking it: its certificate and
        key (none with --insecure)."""
        creds = self.plan.credentials
        if creds is None:
            return {}
        c = creds.robot(rid)
        return {f"keys/{rid}.pem": c.cert.read_text(), f"keys/{rid}.key": c.key.read_text()}

    def agent_flags(self, rid: str, parent_pid: int) -> list[str]:
        """The agent flags of robot ``rid``, watching ``parent_pid`` (the plan writes them)."""
        return self.plan.agent_flags(
            rid,
            endpoints=self.endpoints,
            router=self.router_endpoint,
            log=self.dir.robot_log(rid).resolve(),
            parent_pid=parent_pid,
        )

    def env(self) -> dict[str, str]:
        """Every process of the run (agents, the zygote) carries GNNL2_RUN=<run id> and
        GNNL2_ORCHESTRATOR=<pid> in its environment: a forked robot's command line is the
        zygote's, so this is how a test (or a user) finds a run's processes by PID."""
        env = dict(os.environ)
        env["GNNL2_RUN"], env["GNNL2_ORCHESTRATOR"] = self.plan.run_id, str(os.getpid())
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        return env

    def _make_credentials(self) -> tuple[tuple[str, str, str] | None, dict | None]:
        """The run's CA and certificates (orchestrator/credentials.py), timed; the router's
        TLS files and ACL (None, None with --insecure)."""
        plan, topology = self.plan, self.plan.topology
        creds = plan.credentials
        if creds is None:
            return None, None
        t0 = time.monotonic()
        # a robot with an endpoint may be reached on another host: its certificate names it
        hosts = {r.id: credentials.reached_at(r.endpoint) for r in topology.robots}
        router_hosts = credentials.reached_at(self.router_endpoint)  # the --router host
        lay = plan.layout
        if lay is not None:  # --netns: every address of every robot, and the router's
            hosts = {rid: lay.hosts(rid) for rid in topology.ids}
            router_hosts = [lay.router_addr]
        workers: dict[str, list[str]] = {}
        if plan.hostsfile is not None:  # --hosts: a robot is reached at its host's address
            address = {h.name: h.address for h in plan.hostsfile.hosts}
            hosts = {rid: [address[h]] for rid, h in plan.placement.items()}
            workers = {name: [a] for name, a in address.items()}
        credentials.make(
            creds.root, topology.ids, hosts, plan.credentials_valid_s(), router_hosts,
            keep=plan.options.keep_credentials, workers=workers,
        )  # fmt: skip
        self.credentials_s = time.monotonic() - t0
        self.progress.milestone(
            f"credentials for {len(topology)} robots in {self.credentials_s:.2f} s"
        )
        o = creds.orchestrator
        tls = (str(creds.ca), str(o.cert), str(o.key))
        return tls, router_acl(plan.run_id, topology.ids, workers)

    def _make_network(self, net: Network) -> None:
        """--netns: sweep what dead runs left, then make this run's network (timed)."""
        t0 = time.monotonic()
        swept = netns.sweep()
        if swept:
            self.progress.milestone(f"removed {len(swept)} namespace(s) dead runs left")
        self.dir.write_json(self.dir.root / "network.json", net.layout.to_dict())
        net.create()
        self.network_s = time.monotonic() - t0
        self.progress.milestone(
            f"network: {len(net.layout.ids)} namespaces, {len(net.layout.links)} links in "
            f"{self.network_s:.2f} s"
        )
