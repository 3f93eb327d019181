#!/usr/bin/env bash
# Train the six shipped models (local/global x T=2,4,8) on the paper's data setting
# (100,000 random geometric graphs, |V| in {9,10,11}) and export them to weights/.
#   scripts/train_shipped.sh [EPOCHS] [DECAY_EPOCHS]
# EPOCHS defaults to the paper's 100; DECAY_EPOCHS to -1, a linear learning-rate decay to 0
# over all epochs, the recipe all six shipped models were trained with (session 3); 0 is the
# paper's constant rate, which collapses T = 8 training here (weights/README.md).
# Global pools as shipped: readout_mean at T = 4 and 8, mean at T = 2.
# Each run resumes from runs/<name>/checkpoint.pt, so rerunning continues a stopped queue.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=${PY:-.venv/bin/python}
EPOCHS=${1:-100}
DECAY=${2:--1}
for spec in "local 8 mean" "global 8 readout_mean" "local 4 mean" "global 4 readout_mean" \
  "local 2 mean" "global 2 mean"; do
  set -- $spec
  "$PY" -m trainer train --readout "$1" --steps "$2" --global-pool "$3" --epochs "$EPOCHS" \
    --decay-epochs "$DECAY" --out "weights/$1-T$2.l2w" --no-progress
done
