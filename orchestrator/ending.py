"""The end of a run (a part of runner.TeamRun): stop the fault injectors and the team, close
the router and the network, delete the private keys; then the summary, built from the run's
record, drawn (topology.png; a moving run's tracking.png and snapshots.png too) and written
once.

    ending = Ending(plan, run_dir, supervisor, progress, injector, net_injector, network)
    ended = ending.tear_down(control, t_start)     # what the router saw, how each robot ended
    summary = ending.write(record, picture=True)   # record: a results.assemble.RunRecord
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from typing import Any, NamedTuple

from agent import wire
from agent.world import Timeline
from orchestrator import credentials
from orchestrator.control import Control
from orchestrator.hosts import HostRun
from orchestrator.inject import Injector, NetInjector
from orchestrator.netns import network as netns
from orchestrator.netns.network import Network
from orchestrator.plan import Plan
from orchestrator.progress import Progress
from orchestrator.results import tracking
from orchestrator.results.assemble import RunRecord, build_summary, read_stats, world
from orchestrator.results.plot import draw, draw_paths, draw_snapshots, draw_tracking
from orchestrator.results.report import LogStats
from orchestrator.results.summary import Summary, write_summary
from orchestrator.rundir import RunDir
from orchestrator.supervisor import Supervisor

#: the longest the workers of --hosts take to send their robots' logs back
COLLECT_S = 60.0


class Ended(NamedTuple):
    """What `Ending.tear_down` collected."""

    stopped: dict[str, str]  # robot id -> the signal that ended it (Supervisor.stop_all)
    ready_seen: set[str]  # robots whose ready token the router saw
    results: dict[str, wire.Result]  # robot id -> its result


class Ending:
    """Ends a run's processes and sessions in order, then writes its summary."""

    def __init__(
        self,
        plan: Plan,
        run_dir: RunDir,
        sup: Supervisor,
        progress: Progress,
        injector: Injector,
        net_injector: NetInjector | None = None,
        network: Network | None = None,
        hosts: HostRun | None = None,
    ) -> None:
        self.plan, self.dir, self.sup, self.progress = plan, run_dir, sup, progress
        self.injector, self.net_injector, self.network = injector, net_injector, network
        self.hosts = hosts
        self.keys_removed = 0
        self.network_removed: list[str] = []

    def stop(self) -> dict[str, str]:
        """Stop whatever still runs: SIGINT, then SIGTERM, then SIGKILL, with the timeouts."""
        running = self.sup.running()
        if running:
            self.progress.milestone(f"stopping {len(running)} agents")
        o = self.plan.options
        return self.sup.stop_all(o.int_timeout_s, o.term_timeout_s)

    def tear_down(self, control: Control | None, t_start: float | None) -> Ended:
        """Stop the faults and the team, close the router (``control``), remove the network
        (after the robots: nothing runs in it then), delete the private keys."""
        self.injector.close()
        if self.net_injector is not None and t_start is not None:
            self.net_injector.close(time.monotonic() - t_start)
        stopped = self.stop()
        if self.hosts is not None:  # their logs into robots/, then each worker ends
            self.hosts.collect(COLLECT_S)
            self.hosts.close(self.plan.options.term_timeout_s + 5.0)
        ready_seen: set[str] = set()
        results: dict[str, wire.Result] = {}
        if control is not None:
            ready_seen = control.seen_ready()
            results = control.snapshot().results
            control.close()
        if self.network is not None:
            # robots started by hand finish on their own (their result is in): a grace
            self.network_removed = self.network.destroy(self.plan.options.exit_grace_s)
        creds = self.plan.credentials
        if creds is not None and not self.plan.options.keep_credentials:
            self.keys_removed = credentials.remove_keys(creds)
        return Ended(stopped, ready_seen, results)

    def fired(self) -> list[dict[str, Any]]:
        """Every fault action sent: the signals', then the network's."""
        net = [] if self.net_injector is None else list(self.net_injector.fired)
        return list(self.injector.fired) + net

    def network_record(self, setup_s: float | None) -> dict[str, Any] | None:
        """--netns: the layout, its cost, the relay's counters, what failed (or None)."""
        if self.network is None:
            return None
        layout = self.network.layout
        return {
            **layout.to_dict(),
            "setup_s": setup_s,
            "relay": self.network.relay_stats or None,
            "removed": len(self.network_removed),
            "left": sorted(set(layout.all_namespaces()) & set(netns.namespaces())),
            "errors": [] if self.net_injector is None else list(self.net_injector.errors),
        }

    def write(self, record: RunRecord, picture: bool) -> Summary:
        """The summary of ``record``; topology.png first (``picture``), then summary.json
        (once, naming the picture)."""
        stats = read_stats(self.plan, record)
        tl = world(self.plan, stats)  # once: for the summary and the moving pictures
        summary = build_summary(self.plan, record, stats, tl)
        if picture:
            summary = self._draw_picture(summary, stats, tl)
        write_summary(self.dir.summary, summary)
        return summary

    def _draw_picture(
        self, s: Summary, stats: Mapping[str, LogStats], tl: Timeline | None
    ) -> Summary:
        """Write topology.png (if matplotlib imports); the summary that records it."""
        topology = self.plan.topology
        title = f"{topology.name}: true lambda_2 = {s.true_lambda2:.3f}"
        if s.mae is not None:
            title += f", MAE = {s.mae:.3f}"
        path = draw(topology, s.estimates, s.statuses(), title, self.dir.picture)
        if path is None:
            return s
        return self._draw_moving(dataclasses.replace(s, picture=str(path)), stats, tl)

    def _draw_moving(
        self, s: Summary, stats: Mapping[str, LogStats], tl: Timeline | None
    ) -> Summary:
        """A moving run's tracking.png (each robot's held estimate, from the logs the summary
        read: results/tracking.py `held`) and snapshots.png; the summary that records them."""
        rows = s.timeline
        if tl is None or rows is None:
            return s
        n = len(rows.round)
        held = {rid: tracking.held(stats[rid], n) for rid in tl.ids}
        name = self.plan.topology.name
        motion = s.motion.motion if s.motion else "moving"
        if s.mission is not None:
            motion = f"{s.mission.controller} controller"
            s = self._draw_paths(s, tl, f"{name}: {motion}")
        track = draw_tracking(
            rows, held, f"{name} ({motion}, {s.estimator.name}): the estimates against the "
            "true lambda_2 per round", self.dir.tracking_picture,
        )  # fmt: skip
        strip = draw_snapshots(tl, f"{name}: {motion}", self.dir.snapshots_picture)
        return dataclasses.replace(
            s,
            tracking_picture=None if track is None else str(track),
            snapshots_picture=None if strip is None else str(strip),
        )

    def _draw_paths(self, s: Summary, tl: Timeline, title: str) -> Summary:
        """A team that acts: paths.png (results/plot.py `draw_paths`); the summary naming it."""
        assert self.plan.mission is not None
        killed = [rid for rid, r in s.robots.items() if r.status != "done"]
        drawn = draw_paths(tl, self.plan.mission.goals, title, self.dir.paths_picture, killed)
        return dataclasses.replace(s, paths_picture=None if drawn is None else str(drawn))
