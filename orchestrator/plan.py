"""One plan: (topology, faults, options) checked and frozen before anything starts.

`make_plan` is the single step between the inputs and a run. It validates every option,
checks that the team fits in memory, resolves ``--weights auto`` and loads the weights file
once, turns the faults into a `FaultSchedule` (data: per-robot hooks and the orchestrator's
signals), picks the run id, and writes each robot's `AgentConfig`. `run` (runner.TeamRun)
and `--dry-run` both use the same plan; nothing after it reads a file again::

    plan = make_plan(topology, faults, options)   # ValueError / FaultError / WeightsError
    plan.lines                                    # the faults with their mechanism
    plan.agent_flags("3", endpoints=..., router=..., log=..., parent_pid=...)  # the one writer
    TeamRun(plan).run()
"""

from __future__ import annotations

import json
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Any

from agent import keys
from agent.config import CLASSICAL_ROUNDS, FLOOD_ROUNDS, MAX_DURATION_S, AgentConfig
from agent.mission import Mission
from agent.weights import Weights, load_weights
from agent.world import MotionOptions, Timeline
from orchestrator import acting, bundle, describe, envelope, moving
from orchestrator.credentials import RunCredentials
from orchestrator.faults import Fault
from orchestrator.hostsfile import HostsError, HostsFile
from orchestrator.hostsfile import load as load_hosts
from orchestrator.inject import FaultSchedule
from orchestrator.netns import network as netns
from orchestrator.netns.network import Layout
from orchestrator.options import RunOptions
from orchestrator.rundir import RunDir, new_run_id
from orchestrator.topology import Topology, TopologyError

#: proportional memory (PSS) of one `python -m agent` process, measured on this machine kind
#: (issue 15: about 34 MB each at 100 robots; RSS 42-46 MB, of it 18 MB private), and of one
#: robot forked from the zygote (benchmarks/bench_team.py: 8.7 MB at 100 robots, with TLS;
#: counted with room to spare)
AGENT_PSS_MB = 34.0
FORKED_PSS_MB = 15.0
#: the lease of a run whose faults act in the network (--netns link faults): at 20 % packet
#: loss on every link a 1 s lease expired on lossy links (TCP's retransmission backoff
#: outlasts it) and zenoh closed them: 20-597 states missing in 5 runs of 5, 2 timed out;
#: at 4 s, 0-5 missing, all ok (benchmarks/netns_loss.py --lease-runs 5, docs/netns.md)
NETWORK_FAULT_LEASE_MS = 4000


def available_mb() -> float | None:
    """MemAvailable from /proc/meminfo, in MB (None where there is no such file)."""
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


def check_memory(robots: int, per_robot_mb: float = AGENT_PSS_MB) -> None:
    """Refuse (ValueError, one line) a team whose agents would not fit in memory."""
    free = available_mb()
    need = robots * per_robot_mb
    if free is not None and need > free:
        raise ValueError(
            f"{robots} local robots need about {need:.0f} MB ({per_robot_mb:g} MB each), but "
            f"only {free:.0f} MB are available: run fewer robots here (start some by hand "
            "on other hosts: an 'endpoint' in the topology)"
        )


def dials(
    rid: str, neighbors: Sequence[str], order: Mapping[str, int], remote: set[str]
) -> list[str]:
    """Neighbours ``rid`` dials: on each link the robot listed later (``order``: each robot's
    index in the topology) dials the earlier one (it is started later, so its peer is already
    listening), except that the local end of a link to a robot on another host dials (remote
    robots cannot reach a loopback endpoint)."""
    out = []
    for n in neighbors:
        if (rid in remote) != (n in remote):
            if n in remote:
                out.append(n)
        elif order[n] < order[rid]:
            out.append(n)
    return out


def default_rounds(estimator: str) -> int:
    """The rounds of an estimator without weights when --rounds is not given."""
    return FLOOD_ROUNDS if estimator == "flood" else CLASSICAL_ROUNDS


@dataclass(frozen=True)
class Plan:
    """Everything a run needs, checked; see the module docstring."""

    topology: Topology
    options: RunOptions  # validated, ``weights`` resolved to a file (gnn)
    weights: Weights | None  # loaded once; None for --estimator classical
    weights_choice: str | None  # why ``--weights auto`` chose the file (None: given)
    faults: tuple[Fault, ...]
    schedule: FaultSchedule
    run_id: str
    #: every robot's configuration except what the launch decides (endpoints, log file)
    agents: Mapping[str, AgentConfig]
    #: --netns: the names and addresses of the run's network (orchestrator/netns/network.py)
    layout: Layout | None = None
    #: --hosts: the hosts file, and robot id -> the host it runs on (orchestrator/hosts.py)
    hostsfile: HostsFile | None = None
    placement: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))
    #: --motion: the team's graph of every round (orchestrator/moving.py); ``topology`` is
    #: then the last round's
    timeline: Timeline | None = None
    motion: MotionOptions | None = None  # --motion: how the team moves
    #: --controller: a team that acts (orchestrator/acting.py): its mission; ``topology``
    #: is then the team at its starts, and the world is scored from the robots' logs
    mission: Mission | None = None

    @property
    def estimator(self) -> str:
        return self.options.estimator

    @property
    def steps(self) -> int:
        """The model rounds: the GNN's T, the classical estimator's rounds, or the flood's
        most rounds."""
        if self.weights is None:
            return self.options.rounds or default_rounds(self.options.estimator)
        if self.timeline is not None and self.options.rounds is not None:
            return self.options.rounds  # a GNN on a moving team: windows of T
        return self.weights.config.steps

    @property
    def readout(self) -> str:
        return "local" if self.weights is None else self.weights.config.readout

    @property
    def model_text(self) -> str:
        """What the robots run, for the report and --dry-run."""
        weights = None if self.weights is None else self.options.weights
        if self.weights is not None and self.steps != self.weights.config.steps:  # windows
            t = self.weights.config.steps
            text = describe.model_text(self.estimator, t, weights, self.readout)
            return f"{text}, {self.steps} rounds in windows of {t}"
        return describe.model_text(self.estimator, self.steps, weights, self.readout)

    @property
    def lines(self) -> list[str]:
        """One line per fault, with its mechanism (``--dry-run`` prints them)."""
        return list(self.schedule.lines)

    @property
    def secure(self) -> bool:
        """Mutual TLS and access control on every link (the default; ``--insecure``: tcp)."""
        return not self.options.insecure

    @cached_property
    def credentials(self) -> RunCredentials | None:
        """Where the run's credentials go (made when the run starts); None with --insecure."""
        return run_credentials(self.options, self.run_id)

    def credentials_valid_s(self) -> float:
        """How long the certificates live: the run's deadlines and 10 minutes, or a day when
        the keys are kept for robots started by hand."""
        if self.options.keep_credentials:
            return 86400.0
        return self.ready_timeout() + self.run_timeout() + 600.0

    def endpoint(self, host_port: str) -> str:
        """``host:port`` (or an endpoint of either scheme) as this run's scheme: tls/ or tcp/."""
        rest = host_port.split("/", 1)[1] if "/" in host_port else host_port
        return f"{'tls' if self.secure else 'tcp'}/{rest}"

    @cached_property
    def remote(self) -> set[str]:
        """Robots the orchestrator does not start (`remote_robots`)."""
        return remote_robots(self.topology, self.options)

    @cached_property
    def _order(self) -> dict[str, int]:
        return {rid: k for k, rid in enumerate(self.topology.ids)}

    @cached_property
    def envelope(self) -> dict[str, Any]:
        """Whether the team is inside the weights' training envelope (envelope.check)."""
        return envelope.check(self.topology, self.weights)

    def ready_timeout(self) -> float:
        return self.options.ready_timeout(len(self.topology))

    def run_timeout(self) -> float:
        rounds = self.steps + min(self.options.agree_rounds, len(self.topology))
        return self.options.run_timeout(rounds, self.schedule.stall_ms(), self.schedule.delay_ms())

    def agent_config(
        self,
        rid: str,
        *,
        endpoints: Mapping[str, str],
        router: str,
        log: str | Path,
        parent_pid: int | None = None,
    ) -> AgentConfig:
        """Robot ``rid``'s full configuration, once its endpoints, log file and parent (the
        process it watches: the orchestrator, or the zygote it is forked from) are known. A
        robot started by hand watches no parent (it keeps its own ready timeout)."""
        base = self.agents[rid]
        peers = dials(rid, base.neighbors, self._order, self.remote)
        if self.layout is not None:  # one address per link, in the robot's namespace
            listen = tuple(self.layout.listen(rid))
            dial = [self.layout.dial(rid, n) for n in peers]
        else:
            listen, dial = (endpoints[rid],), [endpoints[n] for n in peers]
        connect = (*dial, router)
        # every link TLS (a topology's tcp/ endpoint becomes tls/), or plain tcp
        listen = tuple(self.endpoint(e) for e in listen)
        connect = tuple(self.endpoint(e) for e in connect)
        watch = None if rid in self.remote else parent_pid
        return replace(base, log=str(log), listen=listen, connect=connect, parent_pid=watch)

    def hosted_flags(self, rid: str, *, endpoints: Mapping[str, str], router: str) -> list[str]:
        """--hosts: robot ``rid``'s agent flags with the paths of its worker's folder (its
        log ``robots/<id>.jsonl``, ``ca.pem``, ``keys/<id>.pem|.key``, ``weights/<file>``);
        the worker adds ``--parent-pid`` (its zygote)."""
        cfg = self.agent_config(rid, endpoints=endpoints, router=router, log=f"robots/{rid}.jsonl")
        cfg = replace(cfg, weights=f"weights/{Path(cfg.weights).name}" if cfg.weights else "")
        if cfg.secure:
            cfg = replace(
                cfg, tls_ca="ca.pem", tls_cert=f"keys/{rid}.pem", tls_key=f"keys/{rid}.key"
            )
        return [*replace(cfg, parent_pid=None).to_argv(), *self.options.agent_args]

    def exec_prefix(self, rid: str) -> list[str]:
        """What a robot's command starts with to run in its namespace ([] without --netns)."""
        return [] if self.layout is None else self.layout.exec_prefix(rid)

    def security_text(self) -> str:
        """One line: what protects the run's links."""
        where = None if self.credentials is None else self.credentials.root
        kept = self.options.keep_credentials
        return describe.security_text(self.secure, keys_kept=kept, where=where)

    def agent_flags(
        self,
        rid: str,
        *,
        endpoints: Mapping[str, str],
        router: str,
        log: str | Path,
        parent_pid: int | None = None,
    ) -> list[str]:
        """Robot ``rid``'s agent flags: `AgentConfig.to_argv` (the one writer of agent
        flags), then any extra ``agent_args``; what the zygote runs a forked robot with."""
        cfg = self.agent_config(
            rid, endpoints=endpoints, router=router, log=log, parent_pid=parent_pid
        )
        return [*cfg.to_argv(), *self.options.agent_args]

    def agent_argv(self, rid: str, **launch: Any) -> list[str]:
        """The `python -m agent` command line of robot ``rid`` (``launch``: the keywords of
        `agent_flags`)."""
        return [*self.options.agent_command, *self.agent_flags(rid, **launch)]

    def command(self, rid: str, flags: Sequence[str]) -> list[str]:
        """The whole command that starts robot ``rid`` with agent ``flags`` (`agent_flags`):
        the agent command, in its namespace under --netns (``ip netns exec NS ...``)."""
        return [*self.exec_prefix(rid), *self.options.agent_command, *flags]

    def dry_run_text(self) -> str:
        """The plan as ``--dry-run`` prints it: topology, truth, weights, faults with their
        mechanism, and every agent's command line (ports are chosen when the run starts)."""
        topo, o = self.topology, self.options
        lines = [
            f"topology {topo.name} ({topo.source}): {len(topo)} robots, {len(topo.links)} "
            f"links, true lambda_2 {topo.lambda2():.4f}",
            f"{self.model_text}; period {o.period_ms:g} ms"
            + (" (lockstep: rounds off the clock)" if o.lockstep else "")
            + f", round timeout {o.round_timeout_ms:g} ms",
            *moving.describe(self.timeline, self.motion),
            *acting.describe(self),
            "options: " + json.dumps(o.record()),
            self.security_text(),
            f"faults: {len(self.faults)}" + ("" if self.faults else " (fault-free run)"),
            *(f"  {line}" for line in self.lines),
            "agents (ports are chosen when the run starts; each robot the orchestrator starts "
            "also gets --parent-pid: the pid of the orchestrator, or of the zygote it is "
            "forked from):",
        ]
        address = {h.name: h.address for h in self.hostsfile.hosts} if self.hostsfile else {}
        endpoints = {
            r.id: r.endpoint
            or f"tcp/{address.get(self.placement.get(r.id, ''), '127.0.0.1')}:<port-{r.id}>"
            for r in topo.robots
        }
        router = o.router or "tcp/127.0.0.1:<router-port>"
        if self.layout is not None:
            lines[-1:-1] = [self.network_text()]
            router = f"tcp/{self.layout.router_addr}:<router-port>"
        run_dir = RunDir(Path(o.runs_dir) / self.run_id)  # the paths the run will use
        for rid in topo.ids:
            log = run_dir.robot_log(rid)
            flags = self.agent_flags(rid, endpoints=endpoints, router=router, log=log)
            argv = self.command(rid, flags)
            shown = " ".join("python" if a == sys.executable else a for a in argv)
            if rid in self.remote:  # what its host runs, from inside its bundle
                where = bundle.path(run_dir.root, rid)
                start = [*self.exec_prefix(rid), *bundle.AGENT, "--robot-config", bundle.CONFIG]
                start += self.options.agent_args
                lines.append(
                    f"  {rid} (remote): by hand, in its bundle {where}: {' '.join(start)}; "
                    f"robot.json holds (with the bundle's own paths) {shown}"
                )
            elif rid in self.placement:  # what its host's worker forks, in its own folder
                hosted = self.hosted_flags(rid, endpoints=endpoints, router=router)
                lines.append(f"  {rid} (host {self.placement[rid]}): {' '.join(hosted)}")
            else:
                lines.append(f"  {rid}: {shown}")
        return "\n".join(lines)

    def network_text(self) -> str:
        """One line: the run's network (--netns)."""
        lay = self.layout
        assert lay is not None
        router = f"{lay.router_addr} (hub {lay.hub})"
        return describe.network_text(len(lay.ids), len(lay.links), len(lay.relayed), router=router)


def remote_robots(topology: Topology, options: RunOptions) -> set[str]:
    """Robots the orchestrator does not start: an endpoint on another host, or
    ``--by-hand`` under --netns."""
    return topology.remote() | set(options.by_hand)


def run_credentials(options: RunOptions, run_id: str) -> RunCredentials | None:
    """Where run ``run_id``'s credentials go; None with --insecure."""
    if options.insecure:
        return None
    return RunCredentials(RunDir(Path(options.runs_dir) / run_id).credentials)


def check_static(topology: Topology) -> None:
    """A run keeps its robots where the file puts them: its team must be connected (a range
    file may not be: `orchestrator motion` takes it), and a run applies no loss curve (use
    a drop fault). One-line TopologyError."""
    comps = topology.components()
    if len(comps) > 1:
        raise TopologyError(
            f"{topology.source}: the team is disconnected at its positions ({len(comps)} "
            "components); a run needs a connected team (orchestrator motion previews a "
            "moving one)"
        )
    if topology.loss is not None:
        raise TopologyError(
            f"{topology.source}: orchestrator run does not apply a 'loss' curve (orchestrator "
            "motion does); remove it, or give --drop link=A:B,p=P per link"
        )


def make_plan(
    topology: Topology,
    faults: Sequence[Fault] = (),
    options: RunOptions | None = None,
    motion: MotionOptions | None = None,
    mission: Mission | None = None,
) -> Plan:
    """Check every input and freeze the run's plan (nothing is spawned or written).

    Raises a one-line ValueError (an option, memory, the run id), FaultError (a fault that
    does not fit the team) or WeightsError (a weights file)."""
    moves = motion is not None and motion.motion is not None
    given = acting.options(options or RunOptions(), mission, moves)
    acts = given.controller is not None
    given = moving.validated(given, moves or acts)
    _check_team(topology, given, moves, acts)
    options = given.scaled(len(topology))
    remote = remote_robots(topology, options)
    options, hostsfile, placement = _hosts(topology, options)
    per_robot = FORKED_PSS_MB if options.forks else AGENT_PSS_MB
    check_memory(len(topology) - len(remote) - len(placement), per_robot)
    options, weights, why = _weights(topology, options, moves)
    options, steps = _steps(options, weights, moves or acts)
    # moving: faults and the network on every link ever; acting: everyone hears everyone
    tl, linked = None, acting.complete(topology) if acts else topology
    if moves:
        assert motion is not None
        rounds = steps + (options.agree_rounds if options.estimator != "flood" else 0)
        tl = moving.world(topology, motion, options, rounds)
        linked = moving.union_topology(topology, tl)
    schedule = FaultSchedule(tuple(faults), linked, steps)
    schedule.check_network(options.netns, options.period_ms)
    _check_lockstep(options)
    if schedule.net and given.lease_ms is None:  # measured: docs/netns.md, the lease
        options = replace(options, lease_ms=max(options.lease_ms or 0, NETWORK_FAULT_LEASE_MS))
    layout = _layout(linked, options, schedule) if options.netns else None
    run_id = _run_id(topology, options)
    agents = _agents(linked, options, weights, schedule, run_id)
    if tl is not None:
        links = RunDir(Path(options.runs_dir) / run_id).links.resolve()
        agents = moving.moving_agents(agents, str(links), options.rounds)
        topology = moving.final_topology(topology, tl)
    if acts and mission is not None and options.controller is not None:
        agents = acting.agents(agents, mission, options.controller, steps, options.policy)
    return Plan(
        topology=topology,
        options=options,
        weights=weights,
        weights_choice=why,
        faults=tuple(faults),
        schedule=schedule,
        run_id=run_id,
        agents=MappingProxyType(agents),
        layout=layout,
        hostsfile=hostsfile,
        placement=MappingProxyType(placement),
        timeline=tl,
        motion=motion if moves else None,
        mission=mission if acts else None,
    )


def _check_team(topology: Topology, options: RunOptions, moves: bool, acts: bool) -> None:
    """What a moving team needs (orchestrator/moving.py `check`), or a static one
    (`check_static`); a team that acts was checked with its mission (orchestrator/acting.py)."""
    if moves:
        moving.check(topology, options)
    elif not acts:
        check_static(topology)


def _steps(options: RunOptions, weights: Weights | None, moves: bool) -> tuple[RunOptions, int]:
    """The model rounds (and the options with --duration-s resolved): a moving team's or a
    team that acts' (orchestrator/moving.py `rounds_of`: a GNN's windows of T), a GNN's T,
    or the classical or flood estimator's rounds."""
    if moves:
        return moving.rounds_of(options, weights, default_rounds(options.estimator))
    if weights is not None:
        return options, weights.config.steps
    return options, options.rounds or default_rounds(options.estimator)


def _hosts(
    topology: Topology, options: RunOptions
) -> tuple[RunOptions, HostsFile | None, dict[str, str]]:
    """--hosts: the options with the hosts file's router, the file, and where each robot
    runs (one-line ValueError: a malformed file, an unknown robot or host, no router)."""
    if options.hosts is None:
        return options, None, {}
    from orchestrator.options import check_router

    hostsfile = load_hosts(options.hosts)
    placement = hostsfile.place(topology.ids)
    placed = sorted(r.id for r in topology.robots if r.endpoint is not None)
    if placed:
        raise HostsError(
            f"robot(s) {placed} have an 'endpoint': under --hosts each robot listens on its "
            "host's address (drop the endpoints, or --hosts)"
        )
    if options.router is None:
        if hostsfile.router is None:
            raise HostsError(
                f"hosts file {hostsfile.source}: the hosts must reach the router: give it an "
                'address of this machine they reach (--router tcp/ADDR:PORT, or "router" '
                "in the file)"
            )
        try:
            check_router(hostsfile.router)
        except ValueError as exc:
            raise HostsError(f"hosts file {hostsfile.source}: 'router': {exc}") from None
        options = replace(options, router=hostsfile.router)
    return options, hostsfile, placement


def _weights(
    topology: Topology, options: RunOptions, moves: bool = False
) -> tuple[RunOptions, Weights | None, str | None]:
    """--estimator gnn: the options with ``weights`` resolved to a file (``auto`` chooses by
    the team and whether it ``moves``: orchestrator/envelope.py `resolve`), the weights
    loaded once, and why ``auto`` chose them (None: given). Other estimators: the options,
    None, None."""
    if options.estimator != "gnn":
        return options, None, None
    chosen, why, loaded = envelope.resolve(options.weights, topology, moves)
    options = replace(options, weights=Path(chosen).resolve())
    return options, loaded if loaded is not None else load_weights(options.weights), why


def _run_id(topology: Topology, options: RunOptions) -> str:
    """--run-id (checked), or a new one named after the team; its directory must not exist."""
    run_id = options.run_id or new_run_id(topology.name or "team")
    keys.check_id(run_id, "run id")
    if (Path(options.runs_dir) / run_id).exists():
        raise ValueError(
            f"run directory {Path(options.runs_dir) / run_id} exists: pick another --run-id"
        )
    return run_id


def _agents(
    topology: Topology,
    options: RunOptions,
    weights: Weights | None,
    schedule: FaultSchedule,
    run_id: str,
) -> dict[str, AgentConfig]:
    """Every robot's configuration, its fault hooks applied and checked against the model;
    the launch adds its endpoints, log file and parent."""
    # the orchestrator gives up first (its own deadline), then the agents
    agent_ready_s = min(options.ready_timeout(len(topology)) + 10, MAX_DURATION_S)
    creds = run_credentials(options, run_id)
    agents = {}
    for rid in topology.ids:
        base = AgentConfig(
            id=rid,
            neighbors=topology.neighbors(rid),
            weights=str(options.weights) if weights is not None else "",
            estimator=options.estimator,
            rounds=options.rounds if weights is None else None,
            run_id=run_id,
            mode="peer",
            lease_ms=int(options.lease_ms or 0),
            round_timeout_ms=float(options.round_timeout_ms or 0.0),
            period_ms=float(options.period_ms),
            lockstep=options.lockstep,
            ready_timeout_s=agent_ready_s,
            seed=options.seed if options.seed is not None else 0,
            agree_rounds=options.agree_rounds,
            progress_every=1 if options.progress_every is None else options.progress_every,
            team_size=len(topology),  # the roster: input of a model with log_size
        )
        if creds is not None:
            c = creds.robot(rid)
            base = replace(
                base,
                tls_ca=str(creds.ca.resolve()),
                tls_cert=str(c.cert.resolve()),
                tls_key=str(c.key.resolve()),
            )
        agents[rid] = schedule.hooks[rid].apply(base).validate()
        if weights is not None:  # a moving GNN's fault rounds: its windows' rounds
            agents[rid].check_model(weights.config, schedule.steps)
        else:
            agents[rid].check_steps(schedule.steps)
    return agents


def _check_lockstep(options: RunOptions) -> None:
    """--lockstep: rounds off the clock, so it needs the period it replaces, and no
    --netns (the network's faults are timed by that clock)."""
    if options.lockstep and not options.period_ms > 0:
        raise ValueError("--lockstep needs --period-ms P > 0 (the world's time step)")
    if options.lockstep and options.netns:
        raise ValueError("--lockstep does not take --netns (its link faults run on the clock)")


def _layout(topology: Topology, options: RunOptions, schedule: FaultSchedule) -> Layout:
    """--netns: check that it can run here and that the team suits it; its layout."""
    why = netns.unavailable()
    if why is not None:
        raise ValueError(why)
    placed = sorted(r.id for r in topology.robots if r.endpoint is not None)
    if placed:
        raise ValueError(
            f"robot(s) {placed} have an 'endpoint': under --netns the orchestrator gives every "
            "robot its addresses (use --by-hand for robots you start yourself)"
        )
    unknown = sorted(set(options.by_hand) - set(topology.ids))
    if unknown:
        raise ValueError(f"--by-hand: robot(s) {unknown} are not in topology {topology.name!r}")
    relayed = schedule.relayed()
    if relayed and netns.relay_unavailable() is not None:
        raise ValueError(netns.relay_unavailable())
    return Layout.plan(topology.ids, topology.links, relayed=relayed)
