#!/usr/bin/env bash
# The general-model search (issue 10): every candidate at the same small budget
# (10,000 mixed graphs of 4-100 robots, 2,000 validation, 15 epochs, 1 thread each),
# two at a time on the two cores. Each run resumes from its checkpoint when rerun.
#
#   scripts/search_general.sh                 # all candidates
#   scripts/search_general.sh log-mean rand   # some of them
# Logs: runs/search-<name>.log; weights: runs/search-<name>/search-<name>.l2w.
# Compare them with: .venv/bin/python scripts/general_table.py runs/search-*/search-*.l2w
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
DATA=(--family mix --size-range 4 100 --degree 0 14 --aspect 4 --train-count 10000
      --val-count 2000 --batch-nodes 1280 --epochs 15 --threads 1 --no-progress)
# candidates whose name ends in -gw weigh every graph the same in the loss (--graph-weighted)
declare -A CAND=(
  [log-mean-inv-gb3]="--output log --aggregation mean --features one degree log_degree --steps 16 --size-weight inverse --gate-bias 3"
  [log-mean-inv]="--output log --aggregation mean --features one degree log_degree --steps 16 --size-weight inverse"
  [rand4-inv]="--output log --aggregation mean --features one degree log_degree random random random random --steps 16 --size-weight inverse"
  [log-mean-inv-T32]="--output log --aggregation mean --features one degree log_degree --steps 32 --size-weight inverse"
  [log-mean-gw]="--output log --aggregation mean --features one degree log_degree --steps 16 --graph-weighted"
  [rand4-gw]="--output log --aggregation mean --features one degree log_degree random random random random --steps 16 --graph-weighted"
  [paper-loss-gw]="--output linear --aggregation mean --features one degree log_degree --steps 16 --graph-weighted"
  [log-sum-gw]="--output log --aggregation sum --features one degree log_degree --steps 16 --graph-weighted"
  [paper-loss]="--output linear --aggregation mean --features one degree log_degree --steps 16"
  [log-sum]="--output log --aggregation sum --features one degree --steps 16"
  [log-mean]="--output log --aggregation mean --features one degree log_degree --steps 16"
  [size-mean]="--output log --aggregation mean --features one degree log_degree log_size --steps 16 --gate-bias 3"
  [size-sum]="--output log --aggregation sum --features one degree log_degree log_size --steps 16 --gate-bias 3"
  [rand]="--output log --aggregation mean --features one degree log_degree random --steps 16"
  [rand4]="--output log --aggregation mean --features one degree log_degree random random random random --steps 16"
  [log-mean-T32]="--output log --aggregation mean --features one degree log_degree --steps 32"
  [rand4-T32]="--output log --aggregation mean --features one degree log_degree random random random random --steps 32"
)
names=("$@")
[ ${#names[@]} -gt 0 ] || names=(log-sum log-mean rand rand4 paper-loss rand4-T32)
# build the shared data once, before two runs race to write the same cache file
$PY -c "from trainer.data import load_or_generate as g; from trainer.train import TrainConfig
for w in ('uniform', 'inverse'):
    c = TrainConfig(family='mix', size_range=(4, 100), degree=(0, 14), aspect=4,
                    train_count=10000, val_count=2000, size_weight=w)
    g(c.train_spec()); g(c.val_spec())"
run() {
  # shellcheck disable=SC2086
  $PY -m trainer train "${DATA[@]}" ${CAND[$1]} --name "search-$1" > "runs/search-$1.log" 2>&1
}
mkdir -p runs
for ((i = 0; i < ${#names[@]}; i += 2)); do
  run "${names[i]}" &
  [ $((i + 1)) -lt ${#names[@]} ] && run "${names[i + 1]}" &
  wait
done
