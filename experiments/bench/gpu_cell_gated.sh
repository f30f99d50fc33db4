#!/usr/bin/env bash
# One lent-GPU call: the cell's policy steps/s with the contact-gated ball (ttjax/cell/ball_gated.py)
# at 16,384 envs, auto-reset, a smooth command (experiments/bench/cell_bench.py), then the
# same with XLA's command buffers for while loops and conditionals (fewer host round trips per
# substep), then with smaller window batches. Run from the repo root after the wheel install line.
set -u -o pipefail
OUT=${OUT:-runs/gpu}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1 PYTHONPATH=${PYTHONPATH:-$PWD} JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.cache/jax}
PY=${PY:-python3}
STEPS=${STEPS:-100}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
bench() {  # name, extra args
  local name=$1; shift
  timeout ${T_EACH:-200} $PY experiments/bench/cell_bench.py --batches "${BATCHES:-16384}" --steps "$STEPS" --repeats ${REPEATS:-1} \
      --out "$OUT/cell_bench_gated_$name.json" "$@" 2>&1 | grep -v -i warp | tail -n 3
  echo "$name rc=${PIPESTATUS[0]}"
}
for v in ${VARIANTS:-default cmdbuf cap}; do
  case $v in
    default) bench default;;
    cmdbuf) XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" bench cmdbuf;;
    cap) BATCHES=16384 bench cap03 --set ball.mjx.window_capacity_fraction=0.03125;;
    fine) BATCHES=16384 STEPS=10 bench fine --set ball.mjx.gated=false;;
    m05) bench m05 --set ball.mjx.gate_margin_m=0.0005;;
    w20) bench w20 --set ball.mjx.window_s=0.002;;
    m05c32) bench m05c32 --set ball.mjx.gate_margin_m=0.0005 --set ball.mjx.window_capacity_fraction=0.03125;;
  esac
done
