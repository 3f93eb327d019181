#!/usr/bin/env bash
# Train the six shipped models (local/global x T=2,4,8) on the paper's data setting
# and export them to weights/. Usage: scripts/train_shipped.sh [EPOCHS_T8_LOCAL] [EPOCHS_OTHERS]
# Defaults are the paper's 100 epochs. Each run resumes from runs/<name>/checkpoint.pt.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
E8=${1:-100}
E=${2:-$E8}
for spec in "local 8 $E8" "global 8 $E" "local 4 $E" "global 4 $E" "local 2 $E" "global 2 $E"; do
  set -- $spec
  "$PY" -m trainer train --readout "$1" --steps "$2" --epochs "$3" \
    --out "weights/$1-T$2.l2w" --no-progress
done
