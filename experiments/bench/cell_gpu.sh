#!/usr/bin/env bash
# One lent-GPU call for the robot cell (issue 33): (1) the cell's policy steps/s at 16,384 envs,
# (2) the transfer-gap table of the update-24700 policy on 4,096 throws (own sim, one cell factor at
# a time, whole cell) into experiments/results/transfer_gap/ (md, json, png), (3) 300 cell throws
# recorded for `ttjax sysid` (ball.csv) and the robot fit (joints.csv).
# Resumable and time-bounded: each stage writes as it goes; a rerun on the same warm machine skips
# finished transfer-gap worlds (and reuses the XLA cache). Run from the repo root after the wheel
# install line (README), e.g.
#   STAGES="bench gap record" T_GAP=420 bash experiments/bench/cell_gpu.sh
#   SMALL=1 bash experiments/bench/cell_gpu.sh          # CPU dry run at tiny sizes (minutes)
set -u -o pipefail
OUT=${OUT:-runs/gpu}; mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-$PWD} JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.cache/jax}
PY=${PY:-python3}
CELL=${CELL:-experiments/cells/default.yaml}
RUN=${RUN:-experiments/results/h200_bgs_warm_24700}
STAGES=${STAGES:-bench gap record}
if [ "${SMALL:-0}" = 1 ]; then
    BATCHES=${BATCHES:-8}; STEPS=${STEPS:-3}; THROWS=${THROWS:-16}; GAP_BATCH=${GAP_BATCH:-16}
    EPISODES=${EPISODES:-4}; REC_BATCH=${REC_BATCH:-4}; GAP_OUT=${GAP_OUT:-runs/transfer_gap_small}
    REC_OUT=${REC_OUT:-runs/cell_record_small}; DEV=cpu
else
    BATCHES=${BATCHES:-16384}; STEPS=${STEPS:-50}; THROWS=${THROWS:-4096}; GAP_BATCH=${GAP_BATCH:-4096}
    EPISODES=${EPISODES:-300}; REC_BATCH=${REC_BATCH:-300}; GAP_OUT=${GAP_OUT:-experiments/results/transfer_gap}
    REC_OUT=${REC_OUT:-runs/cell_record_300}; DEV=gpu
    nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
fi
for stage in $STAGES; do
  case $stage in
    bench)
      timeout ${T_BENCH:-420} $PY experiments/bench/cell_bench.py --cell "$CELL" --batches "$BATCHES" --steps "$STEPS" \
          --out "$OUT/cell_bench_$DEV.json" 2>&1 | grep -v -i warp | tee "$OUT/cell_bench.log" | tail -n 5
      echo "bench rc=${PIPESTATUS[0]}";;
    gap)
      timeout $(( ${T_GAP:-480} + 60 )) $PY -m ttjax.cell.gap "$RUN" --cell "$CELL" --throws "$THROWS" --batch "$GAP_BATCH" \
          --deadline-s ${T_GAP:-480} --out "$GAP_OUT" 2>&1 | grep -v -i warp | tee "$OUT/gap.log" | grep -E '^\[gap\]|rror' | tail -n 20
      echo "gap rc=${PIPESTATUS[0]}"
      cat "$GAP_OUT/transfer_gap.md" 2>/dev/null; cp -r "$GAP_OUT" "$OUT/" 2>/dev/null;;
    record)
      timeout ${T_REC:-420} $PY -m ttjax.cli cell record --cell "$CELL" --run "$RUN" --episodes "$EPISODES" \
          --batch "$REC_BATCH" --out "$REC_OUT" 2>&1 | grep -v -i warp | tee "$OUT/record.log" | tail -n 14
      echo "record rc=${PIPESTATUS[0]}"
      tar czf "$OUT/$(basename "$REC_OUT").tgz" "$REC_OUT" 2>/dev/null;;
    *) echo "unknown stage $stage (bench, gap, record)"; exit 2;;
  esac
done
