#!/usr/bin/env bash
# The general model's GRU fine-tuned on mixf (the mix and the robot formations, tree and
# clusters held out), then its readouts (trainer head) and error bars (trainer calibrate) into
# runs/cand/ft-cal.l2w. The shipped weights/general.l2w is this script at EPOCHS=10
# COUNT=40000 from the epoch-57 GRU of scripts/train_general_full.sh, which is
# weights/general.l2w of commit 365cc65 (docs/general-model.md):
#   git show 365cc65:weights/general.l2w > runs/general-e57.l2w
#   INIT=runs/general-e57.l2w EPOCHS=10 COUNT=40000 scripts/finetune_general.sh
# (about 4.5 minutes an epoch on one idle thread, then 20 for the head). Without INIT it
# fine-tunes the shipped GRU further. Resumable: runs/ft-mixf-$COUNT/checkpoint.pt (the
# shipped run's is checkpoints/ft-mixf-40000/checkpoint.pt; copy it there to go on with
# EPOCHS above 10). Compare a candidate with benchmarks/trust_table.py --general F --no-flood
# and benchmarks/general_goal.py --weights F.
set -euo pipefail
cd "$(dirname "$0")/.."
EPOCHS=${EPOCHS:-2}
COUNT=${COUNT:-20000}
INIT=${INIT:-weights/general.l2w}
mkdir -p runs/cand
.venv/bin/python -m trainer train --name "ft-mixf-$COUNT" --init "$INIT" \
  --family mixf --size-range 4 100 --degree 0 14 --aspect 4 \
  --train-count "$COUNT" --val-count 1000 --batch-nodes 1280 --epochs "$EPOCHS" --lr 0.0003 \
  --output log --aggregation mean --features one degree log_degree log_size --steps 16 \
  --gate-bias 3 --no-progress --threads 1 --out runs/cand/ft-base.l2w
.venv/bin/python -m trainer head runs/cand/ft-base.l2w --out runs/cand/ft-head.l2w --family mixf \
  --train-count 30000 --epochs 40 --threads 1
.venv/bin/python -m trainer calibrate runs/cand/ft-head.l2w --out runs/cand/ft-cal.l2w
