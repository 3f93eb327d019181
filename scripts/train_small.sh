#!/usr/bin/env bash
# The shipped small-team model, weights/small.l2w (issue 10): teams of 4-20 robots of the
# three families (rgg, er, ws), sum aggregation (robots can count their neighbours), log
# output, T = 8 (covers these teams' diameters), 100,000 graphs, 40 epochs.
# Rerunning resumes from runs/small2/checkpoint.pt; the weights are exported at the end.
#   scripts/train_small.sh [--threads N] [any other trainer flag]
set -euo pipefail
cd "$(dirname "$0")/.."
.venv/bin/python -m trainer train --name small2 \
  --family mix --size-range 4 20 --degree 0 14 --aspect 4 \
  --train-count 100000 --val-count 5000 --batch-nodes 1280 --epochs 40 \
  --output log --aggregation sum --features one degree --steps 8 \
  --out weights/small.l2w --no-progress "$@"
