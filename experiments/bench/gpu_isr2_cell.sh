#!/usr/bin/env bash
# One lent-GPU call (<= 9 minutes) of issue 35's runs, resumable across calls and machines:
#   bash experiments/bench/gpu_isr2_cell.sh [main|scratch]
#   main:    ttjax isr2 --config experiments/isr2_cell.yaml --out runs/isr2_cell (i-S2R + identification
#            against the cell, the i-S2R / S2R / S2R+FT / S2R-Oracle(+FT) variants, the paired comparison)
#   scratch: ttjax train experiments/isr2_cell_scratch.yaml --out runs/isr2_cell_scratch (30,000 updates
#            from random init, the C.1 hit rate every 1,000; --resume once it has checkpoints)
# Each call runs for T seconds (default 500) and packs the run folder to $OUT/<run>.tgz whether it
# finished or not (experiments/bench/pack_run.py: no TensorBoard events, only the newest step of each
# checkpoint folder, split into <run>.tgz.000, .001, ... of 15 MiB where larger: 16 MiB is the most a
# file that comes back may hold). A rerun on the same warm machine resumes from the folder; on a fresh
# machine it first unpacks .gpu/<run>.tgz (or its parts) if present: copy the last call's $OUT/<run>.tgz*
# there and carry them (`carry: [".gpu/<run>.tgz.000", ...]`), else the state a session committed at its
# end (experiments/results/<run>/resume/<run>.tgz.NNN, parts under 5 MB; refresh it with
# `pack_run.py runs/<run> experiments/results/<run>/resume/<run>.tgz --part-mib 4.5`). A call carries
# 64 MiB in all: the working tree with such a state is ~44 MB, so carry only the wheels the runs import
# (mujoco, mujoco_core, mujoco_mjx, trimesh: ~18 MB; move mujoco_studio, pyopengl and glfw out of .whl,
# mujoco imports them only for its viewer and renderers). The stages resume at: sim-round checkpoints (every 10
# updates in isr2, 100 in train), finished seed selections, fine-tuning rounds, evaluations and fits.
# Run from the repo root after the wheel install line (README). SMALL=1: the CPU config (minutes).
set -u -o pipefail
WHAT=${1:-main}
OUT=${OUT:-runs/gpu}; mkdir -p "$OUT" runs .gpu
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-$PWD} JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.cache/jax}
PY=${PY:-python3}
case $WHAT in
  main)
    CONFIG=${CONFIG:-experiments/isr2_cell.yaml}; RUN=${RUN:-runs/isr2_cell}
    [ "${SMALL:-0}" = 1 ] && CONFIG=experiments/isr2_cell_cpu.yaml && RUN=runs/isr2_cell_cpu
    [ ! -d "$RUN" ] && $PY experiments/bench/pack_run.py --unpack ".gpu/$(basename "$RUN").tgz" && echo "restored $RUN"
    KEPT=experiments/results/$(basename "$RUN")/resume/$(basename "$RUN").tgz
    [ ! -d "$RUN" ] && $PY experiments/bench/pack_run.py --unpack "$KEPT" && echo "restored $RUN from $KEPT"
    CMD=($PY -m ttjax.cli isr2 --config "$CONFIG" --out "$RUN")
    KEEP='isr2\]|sysid|\|' ;;
  scratch)
    CONFIG=${CONFIG:-experiments/isr2_cell_scratch.yaml}
    RUN=${RUN:-runs/isr2_cell_scratch}
    [ ! -d "$RUN" ] && $PY experiments/bench/pack_run.py --unpack ".gpu/$(basename "$RUN").tgz" && echo "restored $RUN"
    # else the committed cut-short run (experiments/results/isr2_cell_scratch, its last checkpoint)
    KEPT=experiments/results/$(basename "$RUN")
    # (its metrics.csv committed gzipped when over 5 MB)
    [ ! -d "$RUN" ] && [ -d "$KEPT/checkpoints" ] && mkdir -p "$RUN" && cp -r "$KEPT"/config.json \
      "$KEPT"/checkpoints "$RUN"/ && { if [ -f "$KEPT/metrics.csv.gz" ]; then gzip -dc "$KEPT/metrics.csv.gz" > "$RUN/metrics.csv"; \
      else cp "$KEPT/metrics.csv" "$RUN"/; fi; } && echo "restored $RUN from $KEPT"
    if [ -d "$RUN/checkpoints" ]; then CMD=($PY -m ttjax.cli train "$CONFIG" --out "$RUN" --resume "$RUN")
    else CMD=($PY -m ttjax.cli train "$CONFIG" --out "$RUN"); fi
    KEEP='update|eval|hit' ;;
  *) echo "usage: $0 [main|scratch]" >&2; exit 2 ;;
esac
if [ "${SMALL:-0}" != 1 ]; then nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"; fi
start=$(date +%s)
timeout "${T:-500}" "${CMD[@]}" 2>&1 | grep -v -i warp | tee "$OUT/$WHAT.log" | grep -E "$KEEP" | tail -n 40
rc=${PIPESTATUS[0]}
case $rc in 0) why=finished ;; 124) why="cut at ${T:-500} s: rerun to resume" ;; *) why=failed ;; esac
echo "$WHAT rc=$rc ($why), wall $(( $(date +%s) - start )) s"
[ "$WHAT" = scratch ] && [ -f "$RUN/metrics.csv" ] && $PY -c "
import csv,sys; rows=[r for r in csv.DictReader(open(sys.argv[1])) if r.get('eval_hit_rate')]
[print(f\"update {r['update']}: hit {float(r['eval_hit_rate']):.3f} return {float(r['eval_return_rate']):.3f}\") for r in rows[-30:]]" "$RUN/metrics.csv"
tail -n 3 "$OUT/$WHAT.log"
$PY experiments/bench/pack_run.py "$RUN" "$OUT/$(basename "$RUN").tgz"
