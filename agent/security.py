"""Mutual TLS and access control: only a team's own robots speak on its keys, each as itself.

Identities are certificate common names from one per-run CA (orchestrator/credentials.py):
``robot-<id>`` for robot ``id`` and ``orchestrator`` for the orchestrator's router. A robot
started with ``--tls-ca``, ``--tls-cert`` and ``--tls-key`` makes every link mutual TLS
(zenoh ``transport/link/tls``, ``enable_mtls``, only the ``tls`` protocol: a peer without a
certificate of the run's CA cannot connect at all) and applies this ACL (zenoh
``access_control``, default deny), built from its own id, neighbours and run id:

* from neighbour j (CN ``robot-<j>``), in: ``put`` on ``state/<j>``; ``liveliness_token`` on
  ``alive|ready|done/<j>``: a neighbour speaks only as itself;
* from the orchestrator (CN ``orchestrator``), in: ``liveliness_token`` on ``start`` only;
* from my neighbours and the orchestrator, in: ``declare_subscriber``,
  ``declare_liveliness_subscriber``, ``liveliness_query`` on the run's keys (what zenoh needs
  to deliver my own puts and tokens to them);
* out, to them: ``put`` on my own ``state``, ``progress`` and ``result`` keys,
  ``liveliness_token`` on my own ``alive|ready|done``, and the declarations above;
* anyone else (another robot of the run that is not my neighbour, any other certificate):
  nothing, so it can neither read my states nor feed me its own.

The router's ACL is `router_acl` (used by orchestrator/control.py). What zenoh's ACL cannot
express is checked in the agent (agent/wire.py Inbox): that the ``from`` of a message names
the key's robot (``forged``), that its run and round are this robot's, and the dimension.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from agent import keys

ORCHESTRATOR_CN = "orchestrator"
DECLARES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]


def robot_cn(robot: str) -> str:
    """The certificate common name of robot ``robot``."""
    return f"robot-{robot}"


def tls_settings(ca: str, cert: str, key: str) -> list[tuple[str, object]]:
    """zenoh config (key, value) pairs: every link mutual TLS with this run's CA."""
    return [
        ("transport/link/protocols", ["tls"]),
        (
            "transport/link/tls",
            {
                "root_ca_certificate": ca,
                "listen_private_key": key,
                "listen_certificate": cert,
                "connect_private_key": key,
                "connect_certificate": cert,
                "enable_mtls": True,
            },
        ),
    ]


def _acl(rules: list[dict], subjects: list[dict], policies: list[dict]) -> dict[str, Any]:
    return {
        "enabled": True,
        "default_permission": "deny",
        "rules": rules,
        "subjects": subjects,
        "policies": policies,
    }


def robot_acl(run: str, me: str, neighbors: Sequence[str]) -> dict[str, Any]:
    """The access_control section of robot ``me`` (module docstring)."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for k, j in enumerate(sorted(neighbors)):
        rules.append(
            {
                "id": f"own-{k}",
                "messages": ["put", "liveliness_token"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [
                    keys.state(run, j),
                    keys.alive(run, j),
                    keys.ready(run, j),
                    keys.done(run, j),
                ],
            }
        )
        subjects.append({"id": f"robot-{k}", "cert_common_names": [robot_cn(j)]})
        policies.append({"id": f"p-own-{k}", "rules": [f"own-{k}"], "subjects": [f"robot-{k}"]})
    everything = keys.everything(run)
    mine = [keys.state(run, me), keys.progress(run, me), keys.result(run, me)]
    tokens = [keys.alive(run, me), keys.ready(run, me), keys.done(run, me)]
    rules += [
        {
            "id": "start",
            "messages": ["liveliness_token"],
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [keys.start(run)],
        },
        {
            "id": "declare-in",
            "messages": DECLARES,
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [everything],
        },
        {
            "id": "declare-out",
            "messages": DECLARES,
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [everything],
        },
        {
            "id": "put-out",
            "messages": ["put"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": mine,
        },
        {
            "id": "token-out",
            "messages": ["liveliness_token"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": tokens,
        },
    ]
    fleet = [robot_cn(j) for j in sorted(neighbors)] + [ORCHESTRATOR_CN]
    subjects += [
        {"id": "orchestrator", "cert_common_names": [ORCHESTRATOR_CN]},
        {"id": "fleet", "cert_common_names": fleet},
    ]
    policies += [
        {"id": "p-start", "rules": ["start"], "subjects": ["orchestrator"]},
        {
            "id": "p-fleet",
            "rules": ["declare-in", "declare-out", "put-out", "token-out"],
            "subjects": ["fleet"],
        },
    ]
    return _acl(rules, subjects, policies)


def router_acl(run: str, robots: Iterable[str]) -> dict[str, Any]:
    """The orchestrator router's access_control: robot r may put only its own ``progress``
    and ``result`` and declare only its own ``alive|ready|done`` tokens; the router forwards
    no put at all (states never cross it: they travel robot to robot) and passes on tokens
    (its own ``start``, and the robots', which robots accept only from the robot itself)."""
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    names = []
    for k, r in enumerate(sorted(robots)):
        rules.append(
            {
                "id": f"own-{k}",
                "messages": ["put", "liveliness_token"],
                "flows": ["ingress"],
                "permission": "allow",
                "key_exprs": [
                    keys.progress(run, r),
                    keys.result(run, r),
                    keys.alive(run, r),
                    keys.ready(run, r),
                    keys.done(run, r),
                ],
            }
        )
        subjects.append({"id": f"robot-{k}", "cert_common_names": [robot_cn(r)]})
        policies.append({"id": f"p-own-{k}", "rules": [f"own-{k}"], "subjects": [f"robot-{k}"]})
        names.append(robot_cn(r))
    everything = keys.everything(run)
    rules += [
        {
            "id": "declare-in",
            "messages": DECLARES,
            "flows": ["ingress"],
            "permission": "allow",
            "key_exprs": [everything],
        },
        {
            "id": "out",
            "messages": [*DECLARES, "liveliness_token"],
            "flows": ["egress"],
            "permission": "allow",
            "key_exprs": [everything],
        },
    ]
    subjects.append({"id": "fleet", "cert_common_names": names})
    policies.append({"id": "p-fleet", "rules": ["declare-in", "out"], "subjects": ["fleet"]})
    return _acl(rules, subjects, policies)
