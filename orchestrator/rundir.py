"""The run directory runs/<run-id>/: one fixed home for everything a run leaves behind.

runs/<run-id>/topology.json     the topology as used (documented JSON format)
runs/<run-id>/faults.json       the faults (scenario-file form) and their plan
runs/<run-id>/robots/<id>.jsonl each robot's JSON-lines log (written by the agent)
runs/<run-id>/robots/<id>.out   each robot's stdout and stderr
runs/<run-id>/summary.json      machine-readable summary (orchestrator/results/report.py)
runs/<run-id>/topology.png      the topology with each robot's estimate (if matplotlib)
runs/<run-id>/tracking.png      a moving run: true lambda_2 and the estimates over time
runs/<run-id>/snapshots.png     a moving run: the team's positions and links at a few rounds
runs/<run-id>/credentials/      the run's CA certificate, certificates and keys
                                (orchestrator/credentials.py; keys deleted when it ends)

Making a run directory first deletes the private keys that runs of the same runs directory
whose orchestrator is gone (SIGKILL) left behind (credentials.sweep_stale_keys).
"""

from __future__ import annotations

import datetime
import json
import re
import secrets
from dataclasses import dataclass
from pathlib import Path
from typing import Any


def new_run_id(name: str = "run") -> str:
    """``<name>-<YYYYmmdd-HHMMSS>-<8 hex>``, a valid run id (at most 64 characters)."""
    stem = re.sub(r"[^A-Za-z0-9_-]+", "-", name).strip("-")[:36] or "run"
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    return f"{stem}-{stamp}-{secrets.token_hex(4)}"


@dataclass(frozen=True)
class RunDir:
    """Paths of one run's directory."""

    root: Path

    @classmethod
    def create(cls, runs_dir: str | Path, run_id: str) -> RunDir:
        from orchestrator.credentials import sweep_stale_keys

        sweep_stale_keys(runs_dir)
        root = Path(runs_dir) / run_id
        (root / "robots").mkdir(parents=True, exist_ok=False)
        return cls(root)

    @property
    def run_id(self) -> str:
        return self.root.name

    @property
    def topology(self) -> Path:
        return self.root / "topology.json"

    @property
    def links(self) -> Path:
        """A moving run's links per round (agent/schedule.py), read by every robot."""
        return self.root / "links.json"

    @property
    def timeline(self) -> Path:
        """A moving run's graph per round (orchestrator/preview.py `write_timeline_csv`)."""
        return self.root / "timeline.csv"

    @property
    def faults(self) -> Path:
        return self.root / "faults.json"

    @property
    def summary(self) -> Path:
        return self.root / "summary.json"

    @property
    def credentials(self) -> Path:
        return self.root / "credentials"

    @property
    def picture(self) -> Path:
        return self.root / "topology.png"

    @property
    def tracking_picture(self) -> Path:
        """A moving run's true lambda_2 and estimates over time (results/plot.py)."""
        return self.root / "tracking.png"

    @property
    def snapshots_picture(self) -> Path:
        """A moving run's positions and links at a few rounds (results/plot.py)."""
        return self.root / "snapshots.png"

    @property
    def paths_picture(self) -> Path:
        """A team that acts: every robot's path, start and goal (results/plot.py)."""
        return self.root / "paths.png"

    def robot_log(self, robot: str) -> Path:
        return self.root / "robots" / f"{robot}.jsonl"

    def robot_output(self, robot: str) -> Path:
        return self.root / "robots" / f"{robot}.out"

    def write_json(self, path: Path, data: Any) -> Path:
        tmp = path.with_suffix(path.suffix + ".tmp")
        tmp.write_text(json.dumps(data, indent=2, sort_keys=False) + "\n")
        tmp.replace(path)
        return path
