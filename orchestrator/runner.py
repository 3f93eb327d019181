"""One live run of a team: spawn, wait ready, start, inject faults, gather, stop, report.

    with TeamRun(team.plan()) as run:   # orchestrator/plan.py; __exit__ always stops the team
        run.launch()          # router session, then one agent process per robot
        run.wait_ready()      # every ready token seen (or a clear not-ready report)
        run.start()           # start token: round 0 begins
        summary = run.wait()  # until every robot ended or the deadline; then finish()

`TeamRun` keeps the run's clock and coordinates its parts, one job each: the `Launcher`
(orchestrator/launch.py: network, zygote, router, credentials, agents), the `Watch` (below:
the ready barrier and the rounds, with the progress line and each agent's peak RSS), the
`Injector` (orchestrator/inject.py: the faults, from their own timer) and the `Ending`
(orchestrator/ending.py: stop, collect, summary.json).

Every wait has a deadline. Ctrl-C (KeyboardInterrupt) inside a wait stops the team
(SIGINT, SIGTERM, SIGKILL), writes summary.json with status "interrupted" and re-raises.
"""

from __future__ import annotations

import signal
import time

from agent import schedule
from orchestrator import reach
from orchestrator.control import Control
from orchestrator.ending import Ended, Ending
from orchestrator.faults import fault_to_dict
from orchestrator.hosts import HostRun
from orchestrator.inject import Injector, NetInjector
from orchestrator.launch import Launcher
from orchestrator.netns.network import Network
from orchestrator.plan import Plan
from orchestrator.preview import write_timeline_csv
from orchestrator.progress import Progress
from orchestrator.results.assemble import ProcessRecord, RunRecord
from orchestrator.results.summary import Summary
from orchestrator.rundir import RunDir
from orchestrator.supervisor import Supervisor, signals_handled_by


class Watch:
    """The run's two waits, each until a condition or its deadline: the ready barrier and
    the rounds. Meanwhile it updates the progress line and samples every agent's RSS (at
    most every 0.1 s; `rss_max` keeps each one's peak)."""

    def __init__(self, plan: Plan, sup: Supervisor, progress: Progress) -> None:
        self.plan, self.sup, self.progress = plan, sup, progress
        self.rss_max: dict[str, int] = {}
        self._rss_at = 0.0

    def ready(self, ctl: Control, t_spawned: float) -> float | None:
        """Until every robot's ready token is seen: the time it was (monotonic); None once
        the ready deadline passed or a robot exited first."""
        deadline = t_spawned + self.plan.ready_timeout()
        want = set(self.plan.topology.ids)
        while True:
            ready = ctl.snapshot().ready
            if want <= ready:
                t_ready = time.monotonic()
                self.progress.milestone(f"all {len(want)} ready in {t_ready - t_spawned:.2f} s")
                return t_ready
            dead = [c.name for c in self.sup.children.values() if not c.running]
            if dead or time.monotonic() >= deadline:
                why = f"exited: {', '.join(dead)}" if dead else "deadline passed"
                self.progress.milestone(f"not ready ({why}); missing {sorted(want - ready)}")
                return None
            self.sample_rss()
            self.progress.update(f"ready {len(ready & want)}/{len(want)}")
            ctl.wait_changed(0.02)

    def rounds(self, ctl: Control, injector: Injector, deadline: float) -> bool:
        """Until every robot ended (or, once every running robot's result is in and no fault
        is pending, the exit grace passed): False, or True when ``deadline`` came first.
        Keeps ``injector.finished`` current (a time fault due after its robot finished is
        not fired)."""
        grace_until: float | None = None
        remote = self.plan.remote
        while True:
            snap = ctl.snapshot()
            alive, progress, results = snap.alive, snap.progress, snap.results
            injector.finished = set(results)
            running = {c.name for c in self.sup.children.values() if c.running}
            waiting_remote = {r for r in remote if r not in results and r in alive}
            now = time.monotonic()
            if not running and not waiting_remote:
                return False
            if running <= set(results) and not waiting_remote and not injector.pending:
                grace_until = grace_until or now + self.plan.options.exit_grace_s
                if now >= grace_until:
                    return False
            if now >= deadline:
                return True
            self.sample_rss()
            if progress:
                lo, hi = min(progress.values()), max(progress.values())
                self.progress.update(f"rounds {lo}..{hi} of {self.plan.steps}, {len(results)} done")
            ctl.wait_changed(0.005 if grace_until else 0.02)

    def sample_rss(self) -> None:
        now = time.monotonic()
        if now - self._rss_at < 0.1:
            return
        self._rss_at = now
        for c in self.sup.children.values():
            rss = c.rss()
            if rss is not None:
                self.rss_max[c.name] = max(rss, self.rss_max.get(c.name, 0))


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
        self.progress = Progress(plan.options.progress)
        self.hosts = HostRun(plan, self.dir) if plan.hostsfile is not None else None
        self.launcher = Launcher(plan, self.dir, self.sup, self.progress, self.network, self.hosts)
        self.watch = Watch(plan, self.sup, self.progress)
        self.ending = Ending(
            plan, self.dir, self.sup, self.progress, self.injector, self.net_injector,
            self.network, self.hosts,
        )  # fmt: skip
        self.why: dict[str, str] = {}  # robot -> why it never got ready (orchestrator/reach.py)
        self.summary: Summary | None = None
        self.picture = False  # draw topology.png in `finish` (`run` sets it from the options)
        self.t_spawned = self.t_ready = self.t_start = self.t_end = None  # type: float | None
        self.t0_epoch = time.time()
        self.start_epoch: float | None = None
        self.interrupted = self.timed_out = False
        self.dir.write_json(self.dir.topology, plan.topology.to_dict(listed=True))
        if plan.timeline is not None:  # a moving team: every robot reads its rounds' links
            tl = plan.timeline
            schedule.write(self.dir.links, tl.ids, tl.links, plan.options.period_ms)
            write_timeline_csv(tl, self.dir.timeline)
        self.dir.write_json(
            self.dir.faults,
            {"faults": [fault_to_dict(f) for f in plan.faults], "plan": plan.lines},
        )

    # -- what the parts hold ----------------------------------------------------------------
    @property
    def control(self) -> Control | None:
        """The router session (orchestrator/control.py), once `launch` made it."""
        return self.launcher.control

    @property
    def endpoints(self) -> dict[str, str]:
        """Robot id -> the endpoint it listens on (chosen by `launch`)."""
        return self.launcher.endpoints

    @property
    def router_endpoint(self) -> str:
        return self.launcher.router_endpoint

    @property
    def commands(self) -> dict[str, list[str]]:
        """Robot id -> the command that starts it (a remote robot's: to start by hand)."""
        return self.launcher.commands

    @property
    def credentials_s(self) -> float | None:
        return self.launcher.credentials_s

    @property
    def network_s(self) -> float | None:
        return self.launcher.network_s

    @property
    def network_removed(self) -> list[str]:
        return self.ending.network_removed

    @property
    def keys_removed(self) -> int:
        return self.ending.keys_removed

    @property
    def rss_max(self) -> dict[str, int]:
        return self.watch.rss_max

    @property
    def forks(self) -> bool:
        """Local robots are forked from the zygote (RunOptions.forks)."""
        return self.options.forks

    def agent_flags(self, rid: str, parent_pid: int) -> list[str]:
        """The agent flags of robot ``rid``, watching ``parent_pid`` (the plan writes them)."""
        return self.launcher.agent_flags(rid, parent_pid)

    def _ctl(self) -> Control:
        if self.control is None:
            raise RuntimeError("launch() the team first")
        return self.control

    # -- life cycle -----------------------------------------------------------------------
    def launch(self) -> None:
        """Start the zygote (the fork path), open the router, then spawn one agent per local
        robot (orchestrator/launch.py)."""
        self.t_spawned = self.launcher.launch()

    def wait_ready(self) -> bool:
        """Wait until every robot's ready token is seen; False on deadline or an early death."""
        ctl = self._ctl()
        if self.launcher.why:  # --hosts: a host's worker never joined, its robots not started
            self.why = dict(self.launcher.why)
            return False
        try:
            self.t_ready = self.watch.ready(ctl, self.t_spawned or time.monotonic())
            if self.t_ready is None:  # TLS probes while the router is open: a line per robot
                snap, sup = ctl.snapshot(), self.sup.children.values()
                exited = [c.name for c in sup if not c.running]
                self.why = reach.why_not_ready(
                    self.plan, self.router_endpoint, self.endpoints, snap.ready, snap.alive, exited
                )
        except KeyboardInterrupt:
            self.interrupted = True
            self.finish()
            raise
        return self.t_ready is not None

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
        deadline = self.t_start + (timeout or self.plan.run_timeout())
        try:
            self.timed_out = self.watch.rounds(ctl, self.injector, deadline)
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
        return self.ending.stop()

    def finish(self) -> Summary:
        """Stop the team, close the router, draw the picture (`picture`), write summary.json
        (once); returns the summary (orchestrator/ending.py).

        A second Ctrl-C (or SIGTERM) meanwhile is ignored: the escalation is bounded."""
        if self.summary is not None:
            return self.summary
        with signals_handled_by(signal.SIG_IGN):  # the escalation is bounded
            ended = self.ending.tear_down(self.control, self.t_start)
            self.progress.close()
            self.summary = self.ending.write(self._record(ended), self.picture)
        return self.summary

    def _record(self, ended: Ended) -> RunRecord:
        """What happened: the processes, results, signals and times (for the summary)."""
        return RunRecord(
            run_dir=self.dir,
            router=self.router_endpoint,
            commands=dict(self.commands),
            processes={
                c.name: ProcessRecord(c.pid, c.returncode, c.exit_signal)
                for c in self.sup.children.values()
            },
            stopped=ended.stopped,
            results=ended.results,
            ready_seen=ended.ready_seen,
            rss_max=dict(self.rss_max),
            fired=self.ending.fired(),
            network=self.ending.network_record(self.network_s),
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
            hosts={} if self.hosts is None else self.hosts.lines(self.t_start or self.t_created),
        )

    def __enter__(self) -> TeamRun:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is KeyboardInterrupt:
            self.interrupted = True
        self.finish()
        if self.sup.leftover():  # pragma: no cover - stop_all ends in SIGKILL
            self.sup.kill_all_now()
