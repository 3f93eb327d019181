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

from agent.weights import Weights, outside_reasons
from orchestrator.topology import Topology


def check(topology: Topology, weights: Weights | None) -> dict[str, Any]:
    """``{"outside": bool, "reasons": [str, ...], "trained_on": envelope | None}``; the
    classical and flood estimators (``weights`` None) have no envelope: never outside."""
    if weights is None:
        return {"outside": False, "reasons": [], "trained_on": None}
    reasons = outside_reasons(topology.adjacency(), weights)
    return {"outside": bool(reasons), "reasons": reasons, "trained_on": weights.envelope}


def warning_line(result: dict[str, Any]) -> str | None:
    """The one line `orchestrator run` prints, or None inside the envelope."""
    if not result["outside"]:
        return None
    return (
        "warning: this team is outside the model's training envelope ("
        + "; ".join(result["reasons"])
        + "): its estimates may be far off"
    )


def shipped_weights() -> list[str]:
    """The names of the shipped models (``weights/*.l2w`` stems), sorted."""
    from orchestrator.options import WEIGHTS_DIR

    return sorted(p.stem for p in WEIGHTS_DIR.glob("*.l2w"))


def resolve_weights(weights: str | Path) -> Path:
    """The file a ``--weights`` argument names: the path itself when it exists or has a
    folder; else a bare name of a shipped model (``global-T8`` or ``global-T8.l2w``, in
    weights/); an unknown bare name raises `WeightsError` listing the shipped ones."""
    from agent.weights import WeightsError
    from orchestrator.options import WEIGHTS_DIR

    path = Path(weights)
    stem = path.name[:-4] if path.name.endswith(".l2w") else path.name
    if path.exists():
        return path
    if len(path.parts) != 1 or str(weights) != path.name:
        if stem in shipped_weights():  # `weights/local-T4.l2w` from another folder
            raise WeightsError(
                f"{weights}: no such file (the shipped model is named by itself, from any "
                f"folder: --weights {stem})"
            )
        return path
    if stem in shipped_weights():
        return WEIGHTS_DIR / f"{stem}.l2w"
    raise WeightsError(
        f"{weights}: no such weights file, and not a shipped model (shipped: auto, "
        f"{', '.join(shipped_weights())})"
    )


def resolve(
    weights: Path, topology: Topology, moving: bool = False
) -> tuple[Path, str | None, Weights | None]:
    """``(file, why, loaded)``: the file ``weights`` names (`resolve_weights`; why and loaded
    None), or for ``auto`` on a ``moving`` team `MOVING_WEIGHTS`, else the paper's local-T8
    or the general model, as agent/weights.py `choose_auto` decides (the paper model only
    inside its envelope, then the narrower calibrated error bar). ``loaded`` is the chosen
    file's weights (so a plan reads each file once)."""
    from agent.weights import choose_auto, load_weights
    from orchestrator.options import AUTO, GENERAL_WEIGHTS, MOVING_WEIGHTS, PAPER_WEIGHTS

    if Path(weights) != AUTO:
        return resolve_weights(weights), None, None
    if moving:
        why = (
            f"a moving team: {MOVING_WEIGHTS.name}, whose windows of 4 rounds tracked "
            'lambda_2 best of the general models (docs/orchestrator.md, "Moving runs")'
        )
        return MOVING_WEIGHTS, why, load_weights(MOVING_WEIGHTS)
    paper, general = load_weights(PAPER_WEIGHTS), load_weights(GENERAL_WEIGHTS)
    names = (PAPER_WEIGHTS.name, GENERAL_WEIGHTS.name)
    which, why = choose_auto(paper, general, topology.adjacency(), names)
    if which == "paper":
        return PAPER_WEIGHTS, why, paper
    return GENERAL_WEIGHTS, why, general
