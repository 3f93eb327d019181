"""Is a team inside what its model was trained on? One warning line if it is not.

The weights file records its training envelope (agent/weights.py: team sizes, mean degrees,
robot degrees, families). A team is outside it when its size, its mean degree or any robot's
degree falls outside those ranges, or when every robot has the same degree and the model has
no random input and no hop readout (an anonymous message-passing network gives every
d-regular team one answer: the 1-WL limit; the hop profile of agent/hops.py is built from the
robots' ids, so it tells such teams apart by their shape). The graph family of a team cannot
be read from its links, so it is reported (the families trained on), not checked.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from agent.weights import Weights, range_reasons
from orchestrator.topology import Topology


def check(topology: Topology, weights: Weights | None) -> dict[str, Any]:
    """``{"outside": bool, "reasons": [str, ...], "trained_on": envelope | None}``; the
    classical estimator (``weights`` None) has no envelope: never outside."""
    if weights is None:
        return {"outside": False, "reasons": [], "trained_on": None}
    env = weights.envelope
    adj = topology.adjacency()
    deg = adj.sum(axis=1)
    n = len(topology)
    reasons = range_reasons(adj, env)
    if (
        n > 1
        and np.all(deg == deg[0])
        and not ("random" in weights.config.features or weights.config.uses_hops)
    ):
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


def resolve(weights: Path, topology: Topology) -> tuple[Path, str | None, Weights | None]:
    """``(file, why, loaded)``: ``weights`` itself (why and loaded None), or for ``auto`` the
    paper's local-T8 when the team is inside its training envelope (9-11 robots of its
    degrees: there it is the most accurate, weights/README.md) and the general model
    otherwise. ``loaded`` is the chosen file's weights when choosing had to read it (so a
    plan reads each file once)."""
    from agent.weights import load_weights
    from orchestrator.options import AUTO, GENERAL_WEIGHTS, PAPER_WEIGHTS

    if Path(weights) != AUTO:
        return Path(weights), None, None
    n = len(topology)
    paper = load_weights(PAPER_WEIGHTS)
    outside = range_reasons(topology.adjacency(), paper.envelope)
    if not outside:
        why = (
            f"{n} robots inside {PAPER_WEIGHTS.name}'s training envelope: the paper model, "
            "the most accurate there (weights/README.md)"
        )
        return PAPER_WEIGHTS, why, paper
    why = f"outside {PAPER_WEIGHTS.name}'s envelope ({'; '.join(outside)})"
    return GENERAL_WEIGHTS, why, None
