"""Write schemas/summary-v<N>.schema.json, the JSON Schema of summary.json, from its records.

    .venv/bin/python scripts/summary_schema.py    # after changing orchestrator/results/summary.py

The schema is generated from the typed records (orchestrator/results/summary.py `json_schema`);
tests/orchestrator/test_orch_summary.py fails while the file and the records differ.
"""

from __future__ import annotations

from pathlib import Path

from orchestrator.results.summary import SUMMARY_VERSION, schema_text

OUT = Path(__file__).resolve().parents[1] / "schemas" / f"summary-v{SUMMARY_VERSION}.schema.json"

if __name__ == "__main__":
    OUT.write_text(schema_text())
    print(f"wrote {OUT}")
