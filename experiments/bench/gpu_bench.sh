#!/usr/bin/env bash
# One lent-GPU call: the env, BGS-update and ball benchmarks, each bounded in time, JSON under
# $OUT (or ./runs/gpu_bench). Run from the repo root after the wheel install line (README).
set -u -o pipefail
OUT=${OUT:-runs/gpu_bench}; mkdir -p "$OUT"
export PYTHONUNBUFFERED=1
nvidia-smi --query-gpu=name,memory.total,driver_version --format=csv,noheader | tee "$OUT/gpu.txt"
step() { local t=$1 name=$2; shift 2; echo "== $name"; timeout "$t" "$@" > "$OUT/$name.log" 2>&1;
         echo "rc=$?"; grep -v -i warp "$OUT/$name.log" | tail -n 6; }
step 170 env_servo python3 experiments/bench/env_bench.py --batches 16384,65536 --modes servo \
     --kinematics mjx,chain --out "$OUT/env_servo.json"          # the training rollout (ttjax bench env's default)
step 170 env_servo_open python3 experiments/bench/env_bench.py --rollout open-loop --batches 16384,65536 \
     --modes servo --kinematics mjx,chain --steps 100 --out "$OUT/env_servo_open_loop.json"
step 110 bgs_servo python3 experiments/bench/bgs_update.py --mode servo --updates 5 --json
step 90 bgs_15runs python3 experiments/bench/bgs_update.py --mode servo --seeds 3 --players 5 --updates 3 --json
step 110 env_dynamics python3 experiments/bench/env_bench.py --rollout open-loop --batches 4096,16384 --modes dynamics \
     --kinematics chain --steps 50 --out "$OUT/env_dynamics.json"
step 60 ball python3 experiments/bench/ball_cpu.py --balls 65536 --steps 500 --no-dt-scan --out "$OUT/ball_gpu.json"
