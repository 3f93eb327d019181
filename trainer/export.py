"""Export a trained GatedGNN to the torch-free weights file of agent/weights.py."""

from __future__ import annotations

import datetime
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from agent.weights import write_weights
from trainer.model import GatedGNN


def export_model(
    model: GatedGNN,
    path: str | Path,
    provenance: Mapping[str, Any] | None = None,
    envelope: Mapping[str, Any] | None = None,
) -> Path:
    """Write ``model`` with its config, provenance and training envelope; returns the path."""
    tensors = {k: v.detach().cpu().float().numpy() for k, v in model.export_tensors().items()}
    prov = dict(provenance or {})
    prov.setdefault("exported_at", datetime.datetime.now(datetime.timezone.utc).isoformat())
    return write_weights(path, model.config, tensors, prov, envelope)


def model_from_weights(path: str | Path) -> GatedGNN:
    """Rebuild the torch model from a weights file (for evaluation and figures)."""
    import torch

    from agent.weights import load_weights

    w = load_weights(path)
    model = GatedGNN(w.config)
    with torch.no_grad():
        for name, param in model.export_tensors().items():
            param.copy_(torch.from_numpy(w.tensors[name]).float())
    model.eval()
    return model
