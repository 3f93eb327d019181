"""Start a helper process of a run (the zygote, the link relay) the one way."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from collections.abc import Mapping

SETPRIV = shutil.which("setpriv")


def start_helper(
    module: str,
    output: str | os.PathLike[str],
    env: Mapping[str, str] | None = None,
    die_with_parent: bool = True,
    cwd: str | os.PathLike[str] | None = None,
) -> subprocess.Popen[bytes]:
    """``python -m MODULE`` as a helper of the run (the zygote, the link relay): requests on
    its stdin, answers on its stdout, its stderr in ``output``, its own session, and under
    setpriv's parent-death signal (where setpriv exists) so it dies with the orchestrator
    (or with the host's worker that starts it); in folder ``cwd`` if given."""
    cmd = [sys.executable, "-m", module]
    if die_with_parent and SETPRIV is not None:
        cmd = [str(SETPRIV), "--pdeathsig", "KILL", "--", *cmd]
    with open(output, "wb") as err:
        return subprocess.Popen(
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=err,
            env=dict(env) if env is not None else None,
            cwd=cwd,
            start_new_session=True,
            close_fds=True,
        )
