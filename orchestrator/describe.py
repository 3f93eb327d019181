"""One-line descriptions of a run, written once: the plan (``--dry-run``) and the report
(after the run, with what it measured) both print these."""

from __future__ import annotations

from pathlib import Path

#: the security line of a run over plain tcp (``--insecure``)
INSECURE = (
    "security: none (--insecure: plain tcp, anyone who reaches a port can read and steer the team)"
)


def model_text(estimator: str, steps: int, weights: str | Path | None, readout: str) -> str:
    """What the robots run: the weights file (its readout and T) or the estimator."""
    if estimator == "flood":
        return f"estimator flood (link-state flooding, exact; at most {steps} rounds)"
    if weights is None:
        return f"estimator classical (power iteration, {steps} rounds)"
    return f"weights {Path(weights).name} ({readout}, T = {steps})"


def security_text(
    tls: bool,
    *,
    keys_kept: bool,
    where: str | Path | None = None,
    made_s: float | None = None,
    keys_removed: int | None = None,
) -> str:
    """What protects the run's links. Before the run: where its credentials go; after it:
    how long they took and how many private keys were deleted."""
    if not tls:
        return INSECURE
    made = []
    if where is not None:
        made.append(f"made in {where} when the run starts")
    if made_s is not None:
        made.append(f"made in {made_s:.2f} s")
    if keys_kept:
        keys = "private keys kept"
    elif keys_removed is None:
        keys = "private keys deleted when the run ends"
    else:
        keys = f"{keys_removed} private key{'' if keys_removed == 1 else 's'} deleted"
    return f"security: mutual TLS and a per-robot ACL (credentials {', '.join([*made, keys])})"


def network_text(
    robots: int,
    links: int,
    relayed: int,
    *,
    router: str | None = None,
    setup_s: float | None = None,
    left: list[str] | None = None,
) -> str:
    """The run's network (--netns): namespaces, links, the relay; before the run the
    router's address, after it how long it took and whether it is gone."""
    text = (
        f"network: one namespace per robot ({robots}), {links} point-to-point link(s)"
        + (f", {relayed} through the relay (tap devices)" if relayed else "")
        + (f", router on {router}" if router is not None else "")
        + (f", made in {setup_s:.2f} s" if setup_s is not None else "")
    )
    if left is None:
        return text
    if left:
        return text + f"; NOT removed: {', '.join(left)} (orchestrator cleanup)"
    return text + "; every namespace removed at the end"
