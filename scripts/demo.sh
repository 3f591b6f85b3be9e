#!/usr/bin/env bash
# make demo: simulate a short test sequence (seed 9000, never used in training), run the
# default front end (the shipped levelled model, ground-refined) with wheel fusion, print the
# raw-vs-smoothed table and where the report is.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
OUT=${DEMO_OUT:-demo_out}
start=$(date +%s)
echo "== 1/2 simulating the demo sequence (data/sim/sequences/90, seed 9000) =="
$PY -m bevfg sim --preset demo --out data/sim
echo "== 2/2 running the default front end (bev-dwpvo-ground: the shipped levelled model, each frame lifted at the gyro's pitch and roll, ONNX Runtime; its steps' forward motion refined by a ground tracker) with wheel fusion =="
$PY -m bevfg run data/sim/sequences/90 --out "$OUT" --wheel auto --force  # a rerun replaces the last demo
echo "demo finished in $(( $(date +%s) - start )) s; open $OUT/report.md"
