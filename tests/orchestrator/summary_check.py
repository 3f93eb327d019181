"""Check a real summary.json: valid against the published schema, read back by the one
reader, and written by the one writer (the reader's record writes the same bytes)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import jsonschema

from orchestrator.results.summary import SUMMARY_VERSION, RunSummary, load_summary

REPO = Path(__file__).resolve().parents[2]
SCHEMA_FILE = REPO / "schemas" / f"summary-v{SUMMARY_VERSION}.schema.json"
_validator: Any = None


def validator() -> Any:
    """The Draft 2020-12 validator of schemas/summary-v<N>.schema.json (the file, as shipped)."""
    global _validator
    if _validator is None:
        schema = json.loads(SCHEMA_FILE.read_text())
        jsonschema.Draft202012Validator.check_schema(schema)
        _validator = jsonschema.Draft202012Validator(schema)
    return _validator


def check_summary(path: Path) -> RunSummary:
    """Validate one summary.json; its typed record."""
    text = path.read_text()
    validator().validate(json.loads(text))
    summary = load_summary(path)
    assert summary.to_json_text() == text, f"{path}: the record does not write the same bytes"
    return summary


def check_summaries(root: Path) -> list[RunSummary]:
    """Validate every summary.json under ``root`` (a test's tmp_path)."""
    return [check_summary(p) for p in sorted(root.rglob("summary.json"))]
