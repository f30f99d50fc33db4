#!/usr/bin/env bash
# Stroke task on one GPU (for the lead's device runs; not run by the CPU session):
#  1. the full-protocol timing, 1 and 3 seeds vmapped (Table 3: 100 x 100 episodes + 100 x 1000-ball evaluations)
#  2. Table 4's best row in robot mode, 3 seeds, full protocol with 1000-ball per-epoch evaluations
# Outputs under ${OUT:-/tmp/stroke_gpu}. Expect a few minutes each on an H100.
set -euo pipefail
OUT=${OUT:-/tmp/stroke_gpu}
mkdir -p "$OUT"
python experiments/bench/stroke_protocol.py --seeds 1,3 --out "$OUT/stroke_protocol_gpu.json"
python experiments/bench/stroke_robot_row.py --out "$OUT/robot" --seeds 3 --eval-episodes 1000
