#!/usr/bin/env bash
# One lent-GPU call: `ttjax isr2` (default experiments/isr2_gpu_warm.yaml) bounded in time; a rerun
# on the same warm machine resumes (finished iterations, sim-round checkpoints every 10 updates).
# The run folder is tarred under $OUT whether it finished or not. Run from the repo root after the
# wheel install line (README).   CONFIG=... T=seconds RUN=runs/isr2_gpu_warm [--set KEY=VALUE ...]
set -u -o pipefail
OUT=${OUT:-runs/gpu}; mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.cache/jax}
RUN=${RUN:-runs/isr2_gpu_warm}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
timeout ${T:-500} python3 -m ttjax.cli isr2 --config ${CONFIG:-experiments/isr2_gpu_warm.yaml} --out "$RUN" "$@" \
    2>&1 | grep -v -i warp | tee "$OUT/isr2.log" | grep -E 'isr2\]|\|' | tail -n 60
echo "isr2 rc=${PIPESTATUS[0]}"
tail -n 5 "$OUT/isr2.log"
tar czf "$OUT/$(basename "$RUN").tgz" --exclude=tb "$RUN"
