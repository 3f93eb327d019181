"""One live run of a team: spawn, wait ready, start, inject faults, gather, stop, report.

    with TeamRun(team.plan()) as run:   # orchestrator/plan.py; __exit__ always stops the team
        run.launch()          # router session, then one agent process per robot
        run.wait_ready()      # every ready token seen (or a clear not-ready report)
        run.start()           # start token: round 0 begins
        summary = run.wait()  # until every robot ended or the deadline; then finish()

Every wait has a deadline. Ctrl-C (KeyboardInterrupt) inside a wait stops the team
(SIGINT, SIGTERM, SIGKILL), writes summary.json with status "interrupted" and re-raises.
"""

from __future__ import annotations

import dataclasses
import os
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from agent import wire
from agent.security import router_acl
from orchestrator import bundle, credentials, reach
from orchestrator.control import Control
from orchestrator.faults import fault_to_dict
from orchestrator.inject import Injector, NetInjector
from orchestrator.netns import network as netns
from orchestrator.netns.network import Network
from orchestrator.options import AGENT_COMMAND
from orchestrator.plan import Plan
from orchestrator.ports import PortPool
from orchestrator.progress import Progress
from orchestrator.results.assemble import ProcessRecord, RunRecord, build_summary
from orchestrator.results.plot import draw
from orchestrator.results.summary import Summary, write_summary
from orchestrator.rundir import RunDir
from orchestrator.supervisor import Supervisor, signals_deferred, signals_handled_by


class TeamRun:
    """A team being run from its `Plan`; see the module docstring for the life cycle."""

    def __init__(self, plan: Plan) -> None:
        self.t_created = time.monotonic()
        self.plan = plan
        self.topology = plan.topology
        self.options = plan.options
        self.run_id = plan.run_id
        self.steps = plan.steps
        self.remote = plan.remote
        self.dir = RunDir.create(plan.options.runs_dir, plan.run_id)
        self.sup = Supervisor(die_with_parent=plan.options.die_with_parent)
        self.injector = Injector(plan.schedule, self.sup.children)
        self.network: Network | None = None
        self.network_s: float | None = None
        self.network_removed: list[str] = []
        self.net_injector: NetInjector | None = None
        if plan.layout is not None:
            self.network = Network(
                plan.layout,
                plan.run_id,
                seed=plan.options.seed or 0,
                relay_output=self.dir.root / "relay.out",
            )
            self.net_injector = NetInjector(
                plan.schedule, self.network, plan.options.period_ms / 1000.0
            )
        self.control: Control | None = None
        self.progress = Progress(plan.options.progress)
        self.endpoints: dict[str, str] = {}
        self.router_endpoint = ""
        self.commands: dict[str, list[str]] = {}
        self.bundles: dict[str, list[str]] = {}  # remote robot -> its bundle's command
        self.credentials_s: float | None = None
        self.keys_removed = 0
        self.why: dict[str, str] = {}  # robot -> why it never got ready (orchestrator/reach.py)
        self.summary: Summary | None = None
        self.picture = False  # draw topology.png in `finish` (`run` sets it from the options)
        self.rss_max: dict[str, int] = {}
        self._rss_at = 0.0
        self.t_spawned = self.t_ready = self.t_start = self.t_end = None  # type: float | None
        self.t0_epoch = time.time()
        self.start_epoch: float | None = None
        self.interrupted = self.timed_out = False
        self.dir.write_json(self.dir.topology, plan.topology.to_dict())
        self.dir.write_json(
            self.dir.faults,
            {"faults": [fault_to_dict(f) for f in plan.faults], "plan": plan.lines},
        )

    # -- life cycle -----------------------------------------------------------------------
    def launch(self) -> None:
        """Start the zygote (the fork path), open the router, then spawn one agent per local
        robot."""
        if self.network is not None:
            self._make_network(self.network)
        with PortPool() as pool:
            # the zygote first: its imports (about 0.2 s) overlap the credentials and the
            # router's open
            zygote = None
            if self.forks:
                zygote = self.sup.start_zygote(self.dir.root / "zygote.out", self._env())
            if self.options.router is not None:
                self.router_endpoint = self.plan.endpoint(self.options.router)
            else:
                port = pool.reserve()
                host = "127.0.0.1" if self.plan.layout is None else self.plan.layout.router_addr
                self.router_endpoint = self.plan.endpoint(f"{host}:{port}")
                pool.release(port)
            tls, acl = self._make_credentials()
            control = Control(
                self.run_id,
                self.router_endpoint,
                lease_ms=int(self.options.lease_ms or 0),
                tls=tls,
                acl=acl,
                max_sessions=len(self.topology) + 64,
            )
            # A Ctrl-C inside the open would leave a session that nothing closes, and its
            # callback threads keep the interpreter from exiting: hold it until `finish`
            # can close the router.
            with signals_deferred():
                self.control = control
                control.open()
            ports: dict[str, int] = {}
            for r in self.topology.robots:
                if r.endpoint is not None:
                    self.endpoints[r.id] = r.endpoint
                elif self.plan.layout is None:
                    ports[r.id] = pool.reserve()
                    self.endpoints[r.id] = self.plan.endpoint(f"127.0.0.1:{ports[r.id]}")
            forked: list[tuple[str, Sequence[str], list[str], Path, str | None]] = []
            parent = os.getpid() if zygote is None else zygote  # what the robots watch
            for r in self.topology.robots:
                flags = self.agent_flags(r.id, parent)
                self.commands[r.id] = argv = self.plan.command(r.id, flags)
                if r.id in self.remote:  # everything it needs in one folder, to copy
                    self.bundles[r.id] = bundle.for_remote(
                        self.plan, self.dir.root, r.id, self.endpoints, self.router_endpoint
                    )
                    continue
                if r.id in ports:
                    pool.release(ports[r.id])
                out = self.dir.robot_output(r.id)
                if zygote is None:  # the agent's own command sets its handlers first thing
                    quiet = self.options.agent_command == AGENT_COMMAND
                    self.sup.spawn(r.id, argv, out, env=self._env(), quiet_start=quiet)
                    continue
                ns = None if self.plan.layout is None else self.plan.layout.ns(r.id)
                forked.append((r.id, argv, flags, out, ns))
            self.sup.spawn_forked(forked)
        self.t_spawned = time.monotonic()
        self.progress.milestone(f"spawned {len(self.sup.children)} agents ({self.run_id})")
        for rid in sorted(self.remote):  # always shown: someone has to start them
            where = bundle.path(self.dir.root, rid)
            print(f"start robot {rid} by hand in its bundle {where}: "
                  f"{' '.join(self.bundles[rid])}", file=sys.stderr)  # fmt: skip

    @property
    def forks(self) -> bool:
        """Local robots are forked from the zygote (RunOptions.forks)."""
        return self.options.forks

    def _make_credentials(self) -> tuple[tuple[str, str, str] | None, dict | None]:
        """The run's CA and certificates (orchestrator/credentials.py), timed; the router's
        TLS files and ACL (None, None with --insecure)."""
        creds = self.plan.credentials
        if creds is None:
            return None, None
        t0 = time.monotonic()
        # a robot with an endpoint may be reached on another host: its certificate names it
        hosts = {r.id: credentials.reached_at(r.endpoint) for r in self.topology.robots}
        router_hosts = credentials.reached_at(self.router_endpoint)  # the --router host
        lay = self.plan.layout
        if lay is not None:  # --netns: every address of every robot, and the router's
            hosts = {rid: lay.hosts(rid) for rid in self.topology.ids}
            router_hosts = [lay.router_addr]
        credentials.make(
            creds.root, self.topology.ids, hosts, self.plan.credentials_valid_s(), router_hosts,
            keep=self.options.keep_credentials,
        )  # fmt: skip
        self.credentials_s = time.monotonic() - t0
        self.progress.milestone(
            f"credentials for {len(self.topology)} robots in {self.credentials_s:.2f} s"
        )
        o = creds.orchestrator
        tls = (str(creds.ca), str(o.cert), str(o.key))
        return tls, router_acl(self.run_id, self.topology.ids)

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

    def agent_flags(self, rid: str, parent_pid: int) -> list[str]:
        """The agent flags of robot ``rid``, watching ``parent_pid`` (the plan writes them)."""
        return self.plan.agent_flags(
            rid,
            endpoints=self.endpoints,
            router=self.router_endpoint,
            log=self.dir.robot_log(rid).resolve(),
            parent_pid=parent_pid,
        )

    def _env(self) -> dict[str, str]:
        """Every process of the run (agents, the zygote) carries GNNL2_RUN=<run id> and
        GNNL2_ORCHESTRATOR=<pid> in its environment: a forked robot's command line is the
        zygote's, so this is how a test (or a user) finds a run's processes by PID."""
        env = dict(os.environ)
        env["GNNL2_RUN"], env["GNNL2_ORCHESTRATOR"] = self.run_id, str(os.getpid())
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env.setdefault(var, "1")
        return env

    def _ready_timeout(self) -> float:
        return self.plan.ready_timeout()

    def _ctl(self) -> Control:
        if self.control is None:
            raise RuntimeError("launch() the team first")
        return self.control

    def wait_ready(self) -> bool:
        """Wait until every robot's ready token is seen; False on deadline or an early death."""
        ctl, t_spawned = self._ctl(), self.t_spawned or time.monotonic()
        deadline = t_spawned + self._ready_timeout()
        want = set(self.topology.ids)
        try:
            while True:
                ready = ctl.snapshot().ready
                if want <= ready:
                    self.t_ready = time.monotonic()
                    self.progress.milestone(
                        f"all {len(want)} ready in {self.t_ready - t_spawned:.2f} s"
                    )
                    return True
                dead = [c.name for c in self.sup.children.values() if not c.running]
                if dead or time.monotonic() >= deadline:
                    why = f"exited: {', '.join(dead)}" if dead else "deadline passed"
                    self.progress.milestone(f"not ready ({why}); missing {sorted(want - ready)}")
                    self.why = reach.why_not_ready(  # TLS probes while the router is open
                        self.plan, self.router_endpoint, self.endpoints, ready,
                        ctl.snapshot().alive, dead,
                    )  # fmt: skip
                    return False
                self._sample_rss()
                self.progress.update(f"ready {len(ready & want)}/{len(want)}")
                ctl.wait_changed(0.02)
        except KeyboardInterrupt:
            self.interrupted = True
            self.finish()
            raise

    def start(self) -> None:
        """Declare the start token; the faults' clock starts now (network faults due at
        the start act just before it)."""
        if self.net_injector is not None:
            self.net_injector.due(0.0)
        self._ctl().start()
        self.t_start, self.start_epoch = time.monotonic(), time.time()
        # timed faults fire from the injector's own timer thread (orchestrator/inject.py)
        self.injector.start(self.t_start, net=self.net_injector)

    def wait(self, timeout: float | None = None) -> Summary:
        """Run until every robot ended (or the deadline), then `finish`."""
        ctl = self._ctl()
        if self.t_start is None:
            self.start()
        assert self.t_start is not None
        budget = timeout or self.plan.run_timeout()
        deadline, grace_until = self.t_start + budget, None
        try:
            while True:
                snap = ctl.snapshot()
                alive, progress, results = snap.alive, snap.progress, snap.results
                self.injector.finished = set(results)
                running = {c.name for c in self.sup.children.values() if c.running}
                waiting_remote = {r for r in self.remote if r not in results and r in alive}
                now = time.monotonic()
                if not running and not waiting_remote:
                    break
                if running <= set(results) and not waiting_remote and not self.injector.pending:
                    grace_until = grace_until or now + self.options.exit_grace_s
                    if now >= grace_until:
                        break
                if now >= deadline:
                    self.timed_out = True
                    break
                self._sample_rss()
                if progress:
                    lo, hi = min(progress.values()), max(progress.values())
                    self.progress.update(f"rounds {lo}..{hi} of {self.steps}, {len(results)} done")
                ctl.wait_changed(0.005 if grace_until else 0.02)
        except KeyboardInterrupt:
            self.interrupted = True
            self.finish()
            raise
        self.t_end = time.monotonic()
        return self.finish()

    def run(self, picture: bool | None = None) -> Summary:
        """launch, wait_ready, start, wait; the summary (also in summary.json). ``picture``
        overrides the options' (topology.png, drawn before summary.json is written)."""
        self.picture = self.options.picture if picture is None else picture
        with self:
            self.launch()
            if self.wait_ready():
                self.start()
                self.wait()
            summary = self.finish()
        return summary

    # -- ending -----------------------------------------------------------------------------
    def stop(self) -> dict[str, str]:
        """Stop whatever still runs: SIGINT, then SIGTERM, then SIGKILL, with the timeouts."""
        running = self.sup.running()
        if running:
            self.progress.milestone(f"stopping {len(running)} agents")
        return self.sup.stop_all(self.options.int_timeout_s, self.options.term_timeout_s)

    def finish(self) -> Summary:
        """Stop the team, close the router, draw the picture (`picture`), write summary.json
        (once); returns the summary.

        A second Ctrl-C (or SIGTERM) meanwhile is ignored: the escalation is bounded."""
        if self.summary is not None:
            return self.summary
        with signals_handled_by(signal.SIG_IGN):  # the escalation is bounded
            self.injector.close()
            if self.net_injector is not None and self.t_start is not None:
                self.net_injector.close(time.monotonic() - self.t_start)
            stopped = self.stop()
            ready_seen: set[str] = set()
            results: dict[str, wire.Result] = {}
            if self.control is not None:
                ready_seen = self.control.seen_ready()
                results = self.control.snapshot().results
                self.control.close()
            if self.network is not None:  # after the robots: nothing runs in it now
                # robots started by hand finish on their own (their result is in): a grace
                self.network_removed = self.network.destroy(self.options.exit_grace_s)
            creds = self.plan.credentials
            if creds is not None and not self.options.keep_credentials:
                self.keys_removed = credentials.remove_keys(creds)
            self.progress.close()
            summary = build_summary(self.plan, self._record(stopped, ready_seen, results))
            if self.picture:
                summary = self._draw_picture(summary)
            write_summary(self.dir.summary, summary)  # once, after the picture
            self.summary = summary
        return self.summary

    def _draw_picture(self, s: Summary) -> Summary:
        """Write topology.png (if matplotlib imports); the summary that records it."""
        title = f"{self.topology.name}: true lambda_2 = {s.true_lambda2:.3f}"
        if s.mae is not None:
            title += f", MAE = {s.mae:.3f}"
        path = draw(self.topology, s.estimates, s.statuses(), title, self.dir.picture)
        return s if path is None else dataclasses.replace(s, picture=str(path))

    def _record(
        self, stopped: dict[str, str], ready_seen: set[str], results: dict[str, wire.Result]
    ) -> RunRecord:
        """What happened: the processes, results, signals and times (for the summary)."""
        return RunRecord(
            run_dir=self.dir,
            router=self.router_endpoint,
            commands=dict(self.commands),
            processes={
                c.name: ProcessRecord(c.pid, c.returncode, c.exit_signal)
                for c in self.sup.children.values()
            },
            stopped=stopped,
            results=results,
            ready_seen=ready_seen,
            rss_max=dict(self.rss_max),
            fired=list(self.injector.fired)
            + ([] if self.net_injector is None else list(self.net_injector.fired)),
            network=self._network_record(),
            leftover=self.sup.leftover(),
            interrupted=self.interrupted,
            timed_out=self.timed_out,
            t_created=self.t_created,
            t_spawned=self.t_spawned,
            t_ready=self.t_ready,
            t_start=self.t_start,
            t_end=self.t_end,
            t0_epoch=self.t0_epoch,
            start_epoch=self.start_epoch,
            credentials_s=self.credentials_s,
            keys_removed=self.keys_removed,
            why=dict(self.why),
        )

    def _network_record(self) -> dict[str, Any] | None:
        """--netns: the layout, its cost, the relay's counters, what failed (or None)."""
        if self.network is None:
            return None
        return {
            **self.network.layout.to_dict(),
            "setup_s": self.network_s,
            "relay": self.network.relay_stats or None,
            "removed": len(self.network_removed),
            "left": sorted(set(self.network.layout.all_namespaces()) & set(netns.namespaces())),
            "errors": [] if self.net_injector is None else list(self.net_injector.errors),
        }

    def _sample_rss(self) -> None:
        now = time.monotonic()
        if now - self._rss_at < 0.1:
            return
        self._rss_at = now
        for c in self.sup.children.values():
            rss = c.rss()
            if rss is not None:
                self.rss_max[c.name] = max(rss, self.rss_max.get(c.name, 0))

    def __enter__(self) -> TeamRun:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is KeyboardInterrupt:
            self.interrupted = True
        self.finish()
        if self.sup.leftover():  # pragma: no cover - stop_all ends in SIGKILL
            self.sup.kill_all_now()
