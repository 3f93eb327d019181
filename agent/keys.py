"""Zenoh key expressions of a run: the only place they are built (see docs/protocol.md).

Every key of a run lives under ``gnnl2/<run>``::

    gnnl2/<run>/state/<robot>      put    a robot's state for one round (wire.State)
    gnnl2/<run>/alive/<robot>      token  session open, subscribers declared
    gnnl2/<run>/ready/<robot>      token  the robot sees every neighbour's alive token
    gnnl2/<run>/done/<robot>       token  the robot has finished its last round
    gnnl2/<run>/start              token  the orchestrator's start signal
    gnnl2/<run>/progress/<robot>   put    round reached (wire.Progress)
    gnnl2/<run>/result/<robot>     put    final estimate and state (wire.Result)
    gnnl2/<run>/host/<name>/alive  token  a host's worker has joined (orchestrator/worker.py)
    gnnl2/<run>/host/<name>/req    put    the orchestrator's requests to that worker
    gnnl2/<run>/host/<name>/event  put    the worker's reports (forks, exits, logs)

Robot ids and run ids match ``ID_PATTERN`` so no id can contain a separator or a wildcard.
"""

from __future__ import annotations

import re

ROOT = "gnnl2"
#: ids: letters, digits, "_" and "-", 1-64 characters, not starting with "-" (an id is also
#: a command-line value: "--help" must not be one). `is_id` applies it; with ``match``
#: instead of ``fullmatch``, ``$`` also matches before a final newline and "a\n" passed
_ID_RULE = r"[A-Za-z0-9_][A-Za-z0-9_-]{0,63}"
ID_PATTERN = re.compile(rf"^{_ID_RULE}$")

#: kinds of per-robot keys, in the order of the table above
ROBOT_KINDS = ("state", "alive", "ready", "done", "progress", "result")
START = "start"


#: many ids joined by newlines (which no id can hold): `all_ids` checks a list in one match
_IDS_PATTERN = re.compile(rf"(?:{_ID_RULE}\n)*{_ID_RULE}")


def is_id(value: object) -> bool:
    """True when ``value`` is a valid robot or run id: the one place the rule is applied."""
    return isinstance(value, str) and ID_PATTERN.fullmatch(value) is not None


def all_ids(values: list) -> bool:
    """True when every item of ``values`` is a valid id (strings only), as ``fullmatch`` on
    each would say, in one match over all of them: an agreement message carries up to a
    team's worth of ids, and a Python loop over them was most of its decoding."""
    if not values:
        return True
    try:
        joined = "\n".join(values)
    except TypeError:  # an item is not a string
        return False
    # as many newlines as separators: no item holds one of its own
    return joined.count("\n") == len(values) - 1 and bool(_IDS_PATTERN.fullmatch(joined))


def check_id(value: str, what: str = "robot id") -> str:
    """Return ``value`` if it is a valid robot or run id, else raise ValueError naming it."""
    if not is_id(value):
        raise ValueError(f"bad {what} {value!r}: must match {ID_PATTERN.pattern}")
    return value


def prefix(run: str) -> str:
    """``gnnl2/<run>``: the root of every key of one run."""
    return f"{ROOT}/{check_id(run, 'run id')}"


def _robot_key(kind: str, run: str, robot: str) -> str:
    return f"{prefix(run)}/{kind}/{check_id(robot)}"


def state(run: str, robot: str) -> str:
    """Where ``robot`` puts its state for each round."""
    return _robot_key("state", run, robot)


def alive(run: str, robot: str) -> str:
    """``robot``'s alive liveliness token (declared after its subscribers)."""
    return _robot_key("alive", run, robot)


def ready(run: str, robot: str) -> str:
    """``robot``'s ready liveliness token (it sees all its neighbours' alive tokens)."""
    return _robot_key("ready", run, robot)


def done(run: str, robot: str) -> str:
    """``robot``'s done liveliness token (declared after its last round)."""
    return _robot_key("done", run, robot)


def progress(run: str, robot: str) -> str:
    """Where ``robot`` puts the round it has reached."""
    return _robot_key("progress", run, robot)


def result(run: str, robot: str) -> str:
    """Where ``robot`` puts its final result."""
    return _robot_key("result", run, robot)


def start(run: str) -> str:
    """The orchestrator's start liveliness token."""
    return f"{prefix(run)}/{START}"


HOST_KINDS = ("alive", "req", "event")


def host(run: str, name: str, kind: str) -> str:
    """Host ``name``'s worker key of ``kind`` (``HOST_KINDS``): its token, its requests,
    its reports. ``name`` follows the id rule."""
    if kind not in HOST_KINDS:
        raise ValueError(f"unknown host key kind {kind!r}; known: {HOST_KINDS}")
    return f"{prefix(run)}/host/{check_id(name, 'host name')}/{kind}"


def all_hosts(run: str, kind: str) -> str:
    """Wildcard over every host's key of one kind, e.g. ``gnnl2/<run>/host/*/event``."""
    if kind not in HOST_KINDS:
        raise ValueError(f"unknown host key kind {kind!r}; known: {HOST_KINDS}")
    return f"{prefix(run)}/host/*/{kind}"


def parse_host(run: str, key: str) -> str | None:
    """The host name of a host key of ``run`` (any kind), or None."""
    head = prefix(run) + "/host/"
    if not key.startswith(head):
        return None
    name, sep, kind = key[len(head) :].partition("/")
    return name if sep and kind in HOST_KINDS and is_id(name) else None


def all_of(run: str, kind: str) -> str:
    """Wildcard over every robot's key of one kind, e.g. ``gnnl2/<run>/state/*``."""
    if kind not in ROBOT_KINDS:
        raise ValueError(f"unknown key kind {kind!r}; known: {ROBOT_KINDS}")
    return f"{prefix(run)}/{kind}/*"


def everything(run: str) -> str:
    """Wildcard over every key of one run, ``gnnl2/<run>/**`` (one liveliness subscriber)."""
    return f"{prefix(run)}/**"


def parse(run: str, key: str) -> tuple[str, str | None] | None:
    """Split a key of ``run`` into ``(kind, robot)``; ``("start", None)`` for the start token.

    Returns None for a key of another run, an unknown kind or a bad robot id.
    """
    head = prefix(run) + "/"
    if not key.startswith(head):
        return None
    rest = key[len(head) :]
    if rest == START:
        return (START, None)
    kind, sep, robot = rest.partition("/")
    if not sep or kind not in ROBOT_KINDS or not is_id(robot):
        return None
    return (kind, robot)
