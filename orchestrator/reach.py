"""Why a robot never got ready: one line per robot, from TLS probes of what it dials.

Zenoh does not surface a failed link (a TLS handshake refused, an address that does not
answer) to Python, so when a run's robots are not all ready by the deadline the
orchestrator dials, with Python's ``ssl`` and the run's credentials, what they dial
(agent/security.py `tls_probe`): the router's listener (with a robot's certificate, as
every robot dials it) and each missing remote robot's endpoint (with a neighbour's, as the
local end of its link dials it). `why_not_ready` turns the answers into one line per robot
that never got ready, for the summary's ``why`` and the report::

    robot 9: never arrived: tls/10.7.0.2:7447: connection refused (nothing listens there)
    robot 3: cannot join the router at tls/10.7.0.1:17448: TLS handshake failed: IP
        address mismatch, certificate is not valid for '10.7.0.1'.
    robot 8: waits for neighbour(s) 9 (never seen alive)
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from concurrent.futures import ThreadPoolExecutor

from agent.security import tls_probe
from orchestrator.credentials import RunCredentials
from orchestrator.plan import Plan

#: a probe waits this long for a listener to answer
PROBE_TIMEOUT_S = 3.0


def _probe(endpoint: str, creds: RunCredentials | None, rid: str) -> str | None:
    if creds is None:
        return tls_probe(endpoint, None, None, None, PROBE_TIMEOUT_S)
    c = creds.robot(rid)
    return tls_probe(endpoint, str(creds.ca), str(c.cert), str(c.key), PROBE_TIMEOUT_S)


def why_not_ready(
    plan: Plan,
    router: str,
    endpoints: Mapping[str, str],
    ready: Collection[str],
    alive: Collection[str],
    exited: Collection[str] = (),
) -> dict[str, str]:
    """``{robot: reason}`` for every robot not in ``ready`` and not in ``exited`` (an exit
    is in the robot's own status and exit code), probing while the router is still open:
    the router's listener (``router``) first, then every missing remote robot's endpoint
    (``endpoints``). A robot that waits for a neighbour whose ``alive`` token the router
    never saw (a robot is ready once it sees each neighbour's) is named with that
    neighbour."""
    topo, creds = plan.topology, plan.credentials
    missing = [rid for rid in topo.ids if rid not in ready and rid not in exited]
    if not missing:
        return {}
    router_why = _probe(router, creds, missing[0])
    if router_why is not None:
        line = f"cannot join the router at {router_why}"
        return {rid: line for rid in missing}
    remote = [rid for rid in missing if rid in plan.remote and rid in endpoints]

    def probe_remote(rid: str) -> str | None:
        local = [n for n in topo.neighbors(rid) if n not in plan.remote]
        return _probe(plan.endpoint(endpoints[rid]), creds, (local or [rid])[0])

    with ThreadPoolExecutor(max_workers=min(16, len(remote) or 1)) as pool:
        answers = dict(zip(remote, pool.map(probe_remote, remote), strict=True))
    why: dict[str, str] = {}
    for rid in missing:
        if answers.get(rid) is not None:
            why[rid] = f"never arrived: {answers[rid]}"
            continue
        waits = [n for n in topo.neighbors(rid) if n not in alive]
        if waits:
            why[rid] = f"waits for neighbour(s) {', '.join(waits)} (never seen alive)"
        elif rid in answers:
            why[rid] = (
                f"answers at {plan.endpoint(endpoints[rid])} but never joined: can it reach "
                f"the router at {router} from its host?"
            )
        else:
            why[rid] = "no ready token seen (its neighbours and the router answer)"
    return why
