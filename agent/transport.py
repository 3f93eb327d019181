"""The robot's Zenoh configuration: peer links that follow the graph (see docs/protocol.md).

The robot listens on its own endpoints and dials the ones it is given (neighbours, and the
orchestrator's router for control and collection). Multicast scouting is off and gossip
autoconnects only to routers, so peers never mesh: a robot's links are its radio links.
"""

from __future__ import annotations

import json
from collections.abc import Collection

import zenoh

from agent.config import AgentConfig, ConfigError
from agent.security import robot_acl, tls_settings

#: retry dialling a neighbour that is not up yet quickly at first (zenoh's default is 1 s)
CONNECT_RETRY = {"period_init_ms": 50, "period_max_ms": 1000, "period_increase_factor": 2}
KEEP_ALIVE = 4
#: zenoh's shared-memory transport stays off: its handshake takes a counter from a segment
#: shared by the process's sessions, and a router that ran out of them ("No available SHM
#: counters", zenoh debug log) refused every robot past about 350 (docs/scale.md); robots
#: exchange states of about a kilobyte, which zenoh would not put in shared memory anyway
SHARED_MEMORY = False
#: the largest message zenoh reassembles for a robot: the wire's limit and room for headers
MAX_RX_MESSAGE = 2 * 65536


def one_line(exc: BaseException) -> str:
    """The first line of an exception's message (zenoh's errors span several)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else exc.__class__.__name__


def zenoh_config(cfg: AgentConfig, team: Collection[str] | None = None) -> zenoh.Config:
    """Build the session config: the -c file if any, with the flags applied over it.
    ``team``: a moving team's robots but me (agent/schedule.py), whom the access control
    admits (a static robot's admits its neighbours)."""
    try:
        conf = zenoh.Config.from_file(cfg.config) if cfg.config else zenoh.Config()
        settings: list[tuple[str, object]] = [
            ("mode", cfg.mode),
            ("scouting/multicast/enabled", cfg.multicast_scouting),
            ("scouting/gossip/autoconnect", {"peer": ["router"]}),
            # no 500 ms wait for scouted peers at open: the liveliness barrier does the waiting
            ("scouting/delay", 0),
            ("connect/retry", CONNECT_RETRY),
            ("transport/link/tx/lease", cfg.lease_ms),
            ("transport/link/tx/keep_alive", KEEP_ALIVE),
            # no message larger than the wire's limit is reassembled (zenoh's default is
            # 1 GiB: a hostile peer could make a robot buffer that much)
            ("transport/link/rx/max_message_size", MAX_RX_MESSAGE),
            ("transport/shared_memory/enabled", SHARED_MEMORY),
        ]
        if cfg.secure:  # mutual TLS on every link, and who may say what (agent/security.py)
            assert cfg.tls_ca is not None and cfg.tls_cert is not None and cfg.tls_key is not None
            settings += tls_settings(cfg.tls_ca, cfg.tls_cert, cfg.tls_key)
            admitted = sorted(team or cfg.neighbors)
            settings.append(("access_control", robot_acl(cfg.run_id, cfg.id, admitted)))
        if cfg.listen:
            settings.append(("listen/endpoints", list(cfg.listen)))
        if cfg.connect:
            settings.append(("connect/endpoints", list(cfg.connect)))
        for key, value in settings:
            conf.insert_json5(key, json.dumps(value))
    except zenoh.ZError as exc:
        where = f"zenoh config {cfg.config}" if cfg.config else "zenoh settings"
        raise ConfigError(f"{where}: {one_line(exc)}") from None
    return conf
