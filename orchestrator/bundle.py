"""A robot's bundle: everything a robot started by hand on another host needs, in one folder.

``orchestrator run`` writes one for every robot it does not start itself (an ``endpoint``
on another host, or ``--by-hand``), when it has chosen the robot's endpoints, under
``runs/<run-id>/bundles/<id>/``; ``orchestrator bundle RUN_DIR ROBOT -o DIR`` copies one to
``DIR`` (docs/security.md)::

    robot.json           the robot's config file (agent/config.py ``--robot-config``): every
                         option, its paths relative to the bundle
    ca.pem               the run's CA certificate        } absent with --insecure
    robot.pem, robot.key its certificate and private key } (the key mode 0600)
    <weights file>       the weights it runs (--estimator gnn)
    zenoh.json5          the zenoh config file, when the run gives one
    command              the one line to run from inside the bundle

The command is ``python3 -m agent --robot-config robot.json`` (under ``--netns`` after the
robot's ``ip netns exec NS``), so it names no path of the orchestrator's host. The robot
writes its log to ``robot.jsonl`` in the bundle. The key in a bundle of the run directory
is one of the run's keys: it is deleted with them when the run ends, unless
``--keep-credentials`` (orchestrator/credentials.py `RunCredentials.keys`).
"""

from __future__ import annotations

import json
import os
import shutil
from collections.abc import Sequence
from dataclasses import fields, replace
from pathlib import Path
from typing import Any

from agent.config import IDS, AgentConfig

CONFIG, COMMAND, LOG = "robot.json", "command", "robot.jsonl"
CA, CERT, KEY, ZENOH = "ca.pem", "robot.pem", "robot.key", "zenoh.json5"
#: how the bundle's robot is started: the agent of this project, installed on its host
AGENT = ("python3", "-m", "agent")


class BundleError(ValueError):
    """A bundle that cannot be written or copied; the message is one line."""


def path(run_root: str | Path, rid: str) -> Path:
    """Where run ``run_root`` keeps robot ``rid``'s bundle."""
    return Path(run_root) / "bundles" / rid


def config_dict(cfg: AgentConfig) -> dict[str, Any]:
    """``cfg`` as a robot config file (agent/config.py reads it back to ``cfg``): the options
    `AgentConfig.to_argv` writes, as JSON values."""
    default = AgentConfig()
    out: dict[str, Any] = {}
    for f in fields(cfg):
        value, kind = getattr(cfg, f.name), f.metadata["kind"]
        if value == getattr(default, f.name) and f.name not in ("id", "neighbors", "run_id"):
            continue
        if kind.repeat:
            out[f.name] = [kind.text(x) for x in value]
        elif kind is IDS:
            out[f.name] = list(value)
        elif kind.boolean or isinstance(value, int | float | str):
            out[f.name] = value
        else:  # a rule (--delay-ms): its text form
            out[f.name] = kind.text(value)
    return out


def _copy(src: str, dest: Path, mode: int | None = None) -> None:
    if mode is None:
        shutil.copyfile(src, dest)
        return
    fd = os.open(dest, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, mode)
    with os.fdopen(fd, "wb") as out, open(src, "rb") as inp:
        shutil.copyfileobj(inp, out)
    os.chmod(dest, mode)


def write(
    dest: str | Path, cfg: AgentConfig, prefix: Sequence[str] = (), extra: Sequence[str] = ()
) -> list[str]:
    """Write robot ``cfg``'s bundle to ``dest`` (made if needed); returns its command, run
    from inside ``dest`` (``prefix``: the ``ip netns exec NS`` of --netns; ``extra``: agent
    flags after the config file's)."""
    dest = Path(dest)
    try:
        dest.mkdir(parents=True, exist_ok=True)
        local: dict[str, Any] = {"log": LOG, "parent_pid": None}
        if cfg.weights:
            name = Path(cfg.weights).name
            _copy(cfg.weights, dest / name)
            local["weights"] = name
        if cfg.config:
            _copy(cfg.config, dest / ZENOH)
            local["config"] = ZENOH
        if cfg.tls_ca is not None and cfg.tls_cert is not None and cfg.tls_key is not None:
            _copy(cfg.tls_ca, dest / CA)
            _copy(cfg.tls_cert, dest / CERT)
            _copy(cfg.tls_key, dest / KEY, mode=0o600)
            local.update(tls_ca=CA, tls_cert=CERT, tls_key=KEY)
        data = config_dict(replace(cfg, **local))
        (dest / CONFIG).write_text(json.dumps(data, indent=1) + "\n")
        command = [*prefix, *AGENT, "--robot-config", CONFIG, *extra]
        (dest / COMMAND).write_text(" ".join(command) + "\n")
    except OSError as exc:
        raise BundleError(f"{dest}: cannot write the bundle ({exc.strerror or exc})") from None
    return command


def for_run(
    run_root: str | Path,
    rid: str,
    cfg: AgentConfig,
    prefix: Sequence[str] = (),
    extra: Sequence[str] = (),
) -> list[str]:
    """Write robot ``rid``'s bundle into its run (`path`) and link the run's log of it,
    ``robots/<id>.jsonl``, to the bundle's ``robot.jsonl``: a robot started from the bundle
    in place (``--by-hand`` on this host) is read as a local one; a copy elsewhere leaves
    the link dangling (no log). Returns its command (`write`)."""
    dest = path(run_root, rid)
    command = write(dest, cfg, prefix, extra)
    link = Path(run_root) / "robots" / f"{rid}.jsonl"
    try:
        link.unlink(missing_ok=True)
        link.symlink_to(Path("..") / "bundles" / rid / LOG)
    except OSError as exc:
        raise BundleError(f"{link}: cannot link the bundle's log ({exc.strerror or exc})") from None
    return command


def export(run_dir: str | Path, rid: str, out: str | Path) -> Path:
    """Copy robot ``rid``'s bundle from run ``run_dir`` to ``out`` (which must not exist or
    be empty); BundleError (one line) when the run has none or its key is gone."""
    from agent.keys import check_id

    try:
        check_id(rid, "robot id")  # a path inside the run's bundles, never outside
    except ValueError as exc:
        raise BundleError(str(exc)) from None
    src, out = path(run_dir, rid), Path(out)
    if not src.is_dir():
        raise BundleError(
            f"{run_dir}: no bundle for robot {rid!r} (only the robots a run does not start "
            "itself have one: an 'endpoint' on another host, or --by-hand)"
        )
    try:
        cfg = json.loads((src / CONFIG).read_text())
    except (OSError, ValueError) as exc:
        raise BundleError(f"{src / CONFIG}: cannot read the robot's config ({exc})") from None
    if "tls_key" in cfg and not (src / KEY).is_file():
        raise BundleError(
            f"{src / KEY}: the private key is gone (deleted when the run ended): start the run "
            "with --keep-credentials to start robots by hand after it"
        )
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise BundleError(f"{out}: exists and is not an empty folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
        for item in sorted(src.iterdir()):
            if item.name == LOG:
                continue
            _copy(str(item), out / item.name, 0o600 if item.name == KEY else None)
    except OSError as exc:
        raise BundleError(f"{out}: cannot write the bundle ({exc.strerror or exc})") from None
    return out
