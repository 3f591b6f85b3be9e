#!/bin/bash
# The cross-drive study of `bevfg adapt` (experiments/adapt/NOTES.md): adapt the shipped
# simulator-only model without ground truth, then run each model on the three KITTI clips.
#
#   experiments/adapt/run.sh DATA OUT [key=value ...]
#
# DATA holds kitti06_snippet, kitti07_snippet and kitti_raw/2011_09_26; OUT receives the adapted
# models (a_raw_speed, b_07_geometric), one `bevfg run` per (model, clip) in OUT/runs and
# OUT/table.md. Extra key=value overrides go to both adaptations (the study used
# steps=60 lr=0.0002 checkpoint_every=10 threads=1 on two shared cores). Every step resumes.
set -euo pipefail
DATA=$1; OUT=$2; shift 2
RAW=$DATA/kitti_raw/2011_09_26/2011_09_26_drive_0001_sync
K06=$DATA/kitti06_snippet
K07=$DATA/kitti07_snippet
export OMP_NUM_THREADS=${OMP_NUM_THREADS:-1}
PY=${PYTHON:-.venv/bin/python}  # the project's environment
bevfg() { "$PY" -m bevfg "$@"; }

# (a) speed labels from the raw drive's OXTS forward speed and gyro; (b) geometric labels on 07.
bevfg adapt models/bevdwpvo-cpu "$RAW" --out "$OUT/a_raw_speed" --labels speed --no-progress "$@"
bevfg adapt models/bevdwpvo-cpu "$K07" --out "$OUT/b_07_geometric" --labels geometric --no-progress "$@"

run() {  # MODEL_NAME MODEL_DIR CLIP_NAME CLIP_DIR
  local dir=$OUT/runs/$1_$3
  [ -f "$dir/metrics.json" ] && return 0
  bevfg run "$4" --frontend bev-dwpvo --model "$2" --out "$dir" --no-plots --no-progress --force
}
for clip in k06:$K06 k07:$K07 raw:$RAW; do
  name=${clip%%:*}; dir=${clip#*:}
  run shipped models/bevdwpvo-cpu "$name" "$dir"
  run a_raw_speed "$OUT/a_raw_speed" "$name" "$dir"
  run b_07_geometric "$OUT/b_07_geometric" "$name" "$dir"
done
"$PY" -m experiments.adapt.table "$OUT/runs" --out "$OUT/table.md"
