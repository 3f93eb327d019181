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

A robot of a moving team (agent/moving.py) is given the whole team as its "neighbours" here
(agent/transport.py `zenoh_config`: every robot of its links file but itself), so any robot
of the team may become its neighbour and nobody else can; which of them carry states in a
round is the inbox's gate (``off_link``).

The router's ACL is `router_acl` (used by orchestrator/control.py). What zenoh's ACL cannot
express is checked in the agent (agent/wire.py Inbox): that the ``from`` of a message names
the key's robot (``forged``), that its run and round are this robot's, and the dimension.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from typing import Any

from agent import keys

ORCHESTRATOR_CN = "orchestrator"
DECLARES = ["declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"]


#: an X.509 common name holds at most 64 characters (RFC 5280 ub-common-name)
MAX_CN = 64


def host_cn(name: str) -> str:
    """The certificate common name of host ``name``'s worker (orchestrator/worker.py):
    ``host-<name>`` (a host name follows the id rule; a longer one is hashed as robot_cn)."""
    return robot_cn(name).replace("robot-", "host-", 1)


def robot_cn(robot: str) -> str:
    """The certificate common name of robot ``robot``: ``robot-<id>`` when that fits in
    ``MAX_CN`` characters (ids of up to 58), else ``robot-<first 41 characters>~<16 hex of
    the id's SHA-256>`` (64 characters; ``~`` is in no id, so it names no shorter id)."""
    cn = f"robot-{robot}"
    if len(cn) <= MAX_CN:
        return cn
    import hashlib

    return f"robot-{robot[:41]}~{hashlib.sha256(robot.encode()).hexdigest()[:16]}"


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


def _rule(rid: str, messages: list[str], flow: str, key_exprs: list[str]) -> dict[str, Any]:
    return {
        "id": rid,
        "messages": messages,
        "flows": [flow],
        "permission": "allow",
        "key_exprs": key_exprs,
    }


def _own_keys(
    run: str, robots: Iterable[str], kinds: Sequence[Callable[[str, str], str]]
) -> tuple[list[dict], list[dict], list[dict]]:
    """(rules, subjects, policies): each robot (CN robot-<id>) may put and declare tokens on
    its own keys of these kinds (keys.state, keys.alive, ...), in."""
    rules, subjects, policies = [], [], []
    for k, r in enumerate(sorted(robots)):
        own = [kind(run, r) for kind in kinds]
        rules.append(_rule(f"own-{k}", ["put", "liveliness_token"], "ingress", own))
        subjects.append({"id": f"robot-{k}", "cert_common_names": [robot_cn(r)]})
        policies.append({"id": f"p-own-{k}", "rules": [f"own-{k}"], "subjects": [f"robot-{k}"]})
    return rules, subjects, policies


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
    kinds = (keys.state, keys.alive, keys.ready, keys.done)
    rules, subjects, policies = _own_keys(run, neighbors, kinds)
    everything = keys.everything(run)
    mine = [keys.state(run, me), keys.progress(run, me), keys.result(run, me)]
    tokens = [keys.alive(run, me), keys.ready(run, me), keys.done(run, me)]
    rules += [
        _rule("start", ["liveliness_token"], "ingress", [keys.start(run)]),
        _rule("declare-in", DECLARES, "ingress", [everything]),
        _rule("declare-out", DECLARES, "egress", [everything]),
        _rule("put-out", ["put"], "egress", mine),
        _rule("token-out", ["liveliness_token"], "egress", tokens),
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


def router_acl(run: str, robots: Iterable[str], hosts: Iterable[str] = ()) -> dict[str, Any]:
    """The orchestrator router's access_control: robot r may put only its own ``progress``
    and ``result`` and declare only its own ``alive|ready|done`` tokens; the router forwards
    no robot's put (states never cross it: they travel robot to robot) and passes on tokens
    (its own ``start``, and the robots', which robots accept only from the robot itself).
    Each host's worker (CN ``host-<name>``) may put only its own ``event`` and declare its
    own ``alive`` token, and is sent the orchestrator's puts on its own ``req`` key only."""
    robots = sorted(robots)
    kinds = (keys.progress, keys.result, keys.alive, keys.ready, keys.done)
    rules, subjects, policies = _own_keys(run, robots, kinds)
    everything = keys.everything(run)
    rules += [
        _rule("declare-in", DECLARES, "ingress", [everything]),
        _rule("out", [*DECLARES, "liveliness_token"], "egress", [everything]),
    ]
    subjects.append({"id": "fleet", "cert_common_names": [robot_cn(r) for r in robots]})
    policies.append({"id": "p-fleet", "rules": ["declare-in", "out"], "subjects": ["fleet"]})
    hosts = sorted(hosts)
    for k, h in enumerate(hosts):
        mine = [keys.host(run, h, "event"), keys.host(run, h, "alive")]
        rules += [
            _rule(f"host-in-{k}", ["put", "liveliness_token"], "ingress", mine),
            _rule(f"host-out-{k}", ["put"], "egress", [keys.host(run, h, "req")]),
        ]
        subjects.append({"id": f"host-{k}", "cert_common_names": [host_cn(h)]})
        policies.append(
            {
                "id": f"p-host-{k}",
                "rules": [f"host-in-{k}", f"host-out-{k}", "declare-in", "declare-out"],
                "subjects": [f"host-{k}"],
            }
        )
    if hosts:
        rules.append(_rule("declare-out", DECLARES, "egress", [everything]))
    return _acl(rules, subjects, policies)


#: OpenSSL's X509_V_ERR_UNABLE_TO_GET_ISSUER_CERT_LOCALLY: a certificate of another CA
UNKNOWN_ISSUER = 20


def tls_probe(
    endpoint: str, ca: str | None, cert: str | None, key: str | None, timeout_s: float = 3.0
) -> str | None:
    """Dial ``endpoint`` (``tls/host:port``, or ``tcp/``: a plain connect) as a zenoh link
    would: verify the listener's certificate against the run's CA and the address dialled,
    present ``cert``. None when the handshake completes, else the reason in one line (zenoh
    does not surface TLS errors to Python: this is how a run tells why a robot never joined)."""
    import socket
    import ssl

    scheme, _, rest = endpoint.partition("/")
    host, _, port_text = rest.rpartition(":")
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        return f"{endpoint}: not host:port"
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except ConnectionRefusedError:
        return f"{endpoint}: connection refused (nothing listens there)"
    except TimeoutError:
        return f"{endpoint}: no answer in {timeout_s:g} s (unreachable)"
    except OSError as exc:
        return f"{endpoint}: {exc.strerror or exc}"
    with sock:
        if scheme != "tls" or ca is None or cert is None or key is None:
            return None
        ctx = ssl.SSLContext(ssl.PROTOCOL_TLS_CLIENT)
        try:
            ctx.load_verify_locations(ca)
            ctx.load_cert_chain(cert, key)
        except (OSError, ssl.SSLError) as exc:
            return f"{endpoint}: cannot load this run's credentials ({exc})"
        try:
            with ctx.wrap_socket(sock, server_hostname=host) as tls:
                # TLS 1.3: a listener that refuses our certificate says so after the handshake
                tls.settimeout(0.3)
                try:
                    tls.recv(1)
                except TimeoutError:
                    pass
        except ssl.SSLCertVerificationError as exc:
            hint = " (not of this run's CA: another run's credentials?)"
            return (
                f"{endpoint}: TLS handshake failed: certificate verify failed: "
                f"{exc.verify_message}{hint if exc.verify_code == UNKNOWN_ISSUER else ''}"
            )
        except ssl.SSLError as exc:
            return f"{endpoint}: TLS handshake failed: {exc.reason or exc}"
        except TimeoutError:
            return f"{endpoint}: TLS handshake timed out after {timeout_s:g} s"
        except OSError as exc:
            return f"{endpoint}: TLS handshake failed: {exc.strerror or exc}"
    return None
