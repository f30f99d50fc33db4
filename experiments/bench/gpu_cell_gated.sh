#!/usr/bin/env bash
# One lent-GPU call: the cell's policy steps/s with the contact-gated ball (ttjax/cell/ball_gated.py)
# at 16,384 envs, auto-reset, a smooth command (experiments/bench/cell_bench.py): the defaults, then
# the defaults before this session's (line search of 8 iterations in mjx's scan, 1/16 of the batch
# per window round: the baseline on whatever card comes), the line search of 8 unrolled, and 3
# line-search iterations (over the convergence bar on the CPU: cell_ball_gated.py --set-gated
# ls_iterations=3). VARIANTS= picks others (loop4: mjx's solver loop of 4 iterations; it1, m05,
# nostop, chunk4, chunk16, ff256, cmdbuf: XLA command buffers for while loops, cap16: 1/16 of the
# batch per round, unroll: the window's chunk unrolled too (compiles for minutes), fine: 12.5 us
# throughout, analytic: the analytic ball, substep: cell_ball_substep.py). Run from the repo root
# after the wheel install line (assets/ is needed: not from a git-archive copy).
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
for v in ${VARIANTS:-default prev ls8u ls3}; do
  case $v in
    default) bench default;;
    prev) bench prev --set ball.mjx.ls_unrolled=false --set ball.mjx.ls_iterations=8 --set ball.mjx.window_capacity_fraction=0.0625;;
    ls8u) bench ls8u --set ball.mjx.ls_iterations=8;;
    ls3) bench ls3 --set ball.mjx.ls_iterations=3;;
    loop4) bench loop4 --set ball.mjx.solver_unrolled=false --set ball.mjx.solver_iterations=4 --set ball.mjx.ls_iterations=8;;
    it1) bench it1 --set ball.mjx.solver_iterations=1;;
    ff256) bench ff256 --set ball.mjx.free_flight_iterations=256;;
    m05) bench m05 --set ball.mjx.gate_margin_m=0.0005;;
    nostop) bench nostop --set 'ball.mjx.stop_surfaces=[]';;
    chunk16) bench chunk16 --set ball.mjx.window_chunk_substeps=16;;
    chunk4) bench chunk4 --set ball.mjx.window_chunk_substeps=4;;
    cmdbuf) XLA_FLAGS="--xla_gpu_enable_command_buffer=FUSION,CUBLAS,CUBLASLT,CUSTOM_CALL,CUDNN,WHILE,CONDITIONAL" bench cmdbuf;;
    cap16) bench cap16 --set ball.mjx.window_capacity_fraction=0.0625;;
    unroll) T_EACH=${T_EACH_UNROLL:-560} bench unroll --set ball.mjx.chunk_unrolled=true;;
    fine) STEPS=10 bench fine --set ball.mjx.gated=false;;
    analytic) bench analytic --set ball.model=analytic;;  # the floor: the robot, latency, sensing without MuJoCo's ball
    substep) for sv in "unrolled2:solver_unrolled=1 solver_iterations=2" "loop4:solver_unrolled=0 solver_iterations=4 ls_iterations=8"; do
        # one mjx.step of the ball model by batch size (the windows' unit cost)
        name=${sv%%:*}; sets=""; for kv in ${sv#*:}; do sets="$sets --set $kv"; done
        timeout ${T_EACH:-200} $PY experiments/bench/cell_ball_substep.py --batches ${SUB_BATCHES:-64,1024,4096} $sets \
          --out "$OUT/cell_ball_substep_$name.json" 2>&1 | grep -v -i warp | tail -n 3; done;;
  esac
done
