#!/usr/bin/env bash
# Train the six shipped models (local/global x T=2,4,8) on the paper's data setting
# (100,000 random geometric graphs, |V| in {9,10,11}) and export them to weights/.
#   scripts/train_shipped.sh [EPOCHS] [DECAY_EPOCHS]
# EPOCHS defaults to the paper's 100; DECAY_EPOCHS (default 0, the paper's constant
# learning rate) decays the learning rate linearly to 0 over the last epochs.
# Each run resumes from runs/<name>/checkpoint.pt, so rerunning continues a stopped queue.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
EPOCHS=${1:-100}
DECAY=${2:-0}
for spec in "local 8" "global 8" "local 4" "global 4" "local 2" "global 2"; do
  set -- $spec
  "$PY" -m trainer train --readout "$1" --steps "$2" --epochs "$EPOCHS" \
    --decay-epochs "$DECAY" --out "weights/$1-T$2.l2w" --no-progress
done
