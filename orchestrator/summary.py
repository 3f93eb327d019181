"""The summary a run returns: the summary.json dict, with a few typed accessors for tests."""

from __future__ import annotations

from pathlib import Path
from typing import Any


class Summary(dict[str, Any]):
    """summary.json as a dict; ``summary.status``, ``summary.robot("3")["estimate"]``..."""

    path: Path | None = None

    @property
    def status(self) -> str:
        return str(self["status"])

    @property
    def exit_status(self) -> int:
        return int(self["exit_status"])

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    @property
    def robots(self) -> dict[str, dict[str, Any]]:
        return dict(self["robots"])

    def robot(self, rid: str | int) -> dict[str, Any]:
        return dict(self["robots"][str(rid)])

    @property
    def lost(self) -> list[str]:
        return list(self["surviving"]["lost"])

    @property
    def estimates(self) -> dict[str, float | None]:
        return {rid: r["estimate"] for rid, r in self["robots"].items()}

    def statuses(self) -> dict[str, str]:
        return {rid: r["status"] for rid, r in self["robots"].items()}

    @property
    def run_dir(self) -> Path:
        return Path(self["run_dir"])
