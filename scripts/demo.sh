#!/usr/bin/env bash
# make demo: simulate a short test sequence (seed 9000, never used in training), run the
# shipped model with wheel fusion, print the raw-vs-smoothed table and where the report is.
set -euo pipefail
cd "$(dirname "$0")/.."
PY=.venv/bin/python
OUT=${DEMO_OUT:-demo_out}
start=$(date +%s)
echo "== 1/2 simulating the demo sequence (data/sim/sequences/90, seed 9000) =="
$PY -m bevfg sim --preset demo --out data/sim
echo "== 2/2 running the shipped model (models/bevdwpvo-cpu-level: each frame lifted at the gyro's pitch and roll; ONNX Runtime) with wheel fusion =="
$PY -m bevfg run data/sim/sequences/90 --out "$OUT" --wheel auto
echo "demo finished in $(( $(date +%s) - start )) s; open $OUT/report.md"
