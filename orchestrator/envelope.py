"""Is a team inside what its model was trained on? One warning line if it is not.

The weights file records its training envelope (agent/weights.py: team sizes, mean degrees,
robot degrees, families). A team is outside it when its size, its mean degree or any robot's
degree falls outside those ranges, or when every robot has the same degree and the model has
no random input (an anonymous message-passing network gives every d-regular team one answer:
the 1-WL limit). The graph family of a team cannot be read from its links, so it is reported
(the families trained on), not checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agent.weights import Weights
from orchestrator.topology import Topology


def check(topology: Topology, weights: Weights) -> dict[str, Any]:
    """``{"outside": bool, "reasons": [str, ...], "trained_on": envelope | None}``."""
    env = weights.envelope
    deg = topology.adjacency().sum(axis=1)
    n = len(topology)
    reasons: list[str] = []
    if env is None:
        reasons.append("the weights file records no training envelope")
    else:
        lo, hi = env["sizes"]
        if not lo <= n <= hi:
            reasons.append(f"{n} robots, trained on {lo}-{hi}")
        mean = float(deg.mean())
        lo, hi = env["mean_degree"]
        if not lo <= mean <= hi:
            reasons.append(f"mean degree {mean:.2f}, trained on {lo:g}-{hi:g}")
        lo, hi = env["degree"]
        if deg.min() < lo or deg.max() > hi:
            reasons.append(f"robot degrees {int(deg.min())}-{int(deg.max())}, trained on {lo}-{hi}")
    if n > 1 and np.all(deg == deg[0]) and "random" not in weights.config.features:
        reasons.append(
            f"every robot has degree {int(deg[0])} and the model has no random input, so it "
            f"gives every {int(deg[0])}-regular team the same estimate"
        )
    return {"outside": bool(reasons), "reasons": reasons, "trained_on": env}


def warning_line(result: dict[str, Any]) -> str | None:
    """The one line `orchestrator run` prints, or None inside the envelope."""
    if not result["outside"]:
        return None
    return (
        "warning: this team is outside the model's training envelope ("
        + "; ".join(result["reasons"])
        + "): its estimates may be far off"
    )


def resolve(weights: Path, topology: Topology) -> tuple[Path, str | None]:
    """``(file, why)``: ``weights`` itself (why None), or for ``auto`` the paper's local-T8
    for a team of up to options.AUTO_PAPER_MAX_ROBOTS robots and the general model above,
    with the reason."""
    from orchestrator.options import AUTO, AUTO_PAPER_MAX_ROBOTS, GENERAL_WEIGHTS, PAPER_WEIGHTS

    if Path(weights) != AUTO:
        return Path(weights), None
    n, cut = len(topology), AUTO_PAPER_MAX_ROBOTS
    if n <= cut:
        return PAPER_WEIGHTS, (
            f"{n} robots: up to {cut}, {PAPER_WEIGHTS.name} measured closer than "
            f"{GENERAL_WEIGHTS.name} (weights/README.md)"
        )
    return GENERAL_WEIGHTS, (
        f"{n} robots: above {cut}, {GENERAL_WEIGHTS.name} measured closer than "
        f"{PAPER_WEIGHTS.name} (weights/README.md)"
    )
