#!/usr/bin/env bash
# Issue 38's speed bar in one lent-GPU call: the BGS update (seed 000 Table 3 size, servo, chain, from
# the update-24700 policy; one run and 15 runs = 5 players x 3 seeds) timed on the code before the
# issue's changes and on the working tree, alternately (before, after, before, after), on one warm card.
# "Before" is a plain copy of another commit's package, made here (the device gets no git history):
#   BEFORE=88dbff4 bash experiments/bench/gpu_bgs_before_after.sh --prepare   # writes .gpu/before/
# then, on the device, after the wheel install line (README), with carry [".whl", ".gpu/before"]:
#   bash experiments/bench/gpu_bgs_before_after.sh
# 88dbff4 is the commit of the last H100 figure before issue 38 (RESULTS.md: 0.069 / 0.198 s).
# $OUT (or runs/bgs_before_after): summary.txt (one line per timing) and all.tgz (every JSON and log).
set -u -o pipefail
if [ "${1:-}" = --prepare ]; then
  rev=${BEFORE:?BEFORE=<commit>}
  rm -rf .gpu/before && mkdir -p .gpu/before
  git archive "$rev" ttjax envs assets experiments/bench/bgs_update.py | tar -x -C .gpu/before
  git rev-parse "$rev" > .gpu/before/COMMIT
  echo ".gpu/before: $(cat .gpu/before/COMMIT) ($(du -sh .gpu/before | cut -f1))"; exit 0
fi
[ -d .gpu/before/ttjax ] || { echo "no .gpu/before: run with --prepare here and carry it" >&2; exit 2; }
OUT=${OUT:-runs/bgs_before_after}; W=runs/bgs_before_after_work; mkdir -p "$OUT" "$W"
export PYTHONUNBUFFERED=1
SITE=${SITE:-/tmp/site}
INIT=$PWD/experiments/results/h200_bgs_warm_24700
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
bench() {  # tree label runs-args...
  local tree=$1 label=$2; shift 2
  (cd "$tree" && PYTHONPATH=$SITE:$PWD timeout 150 python3 experiments/bench/bgs_update.py --mode servo \
     --kinematics chain --init-from "$INIT" --updates 5 --json "$@") > "$W/$label.json" 2> "$W/$label.err"
  echo "$label rc=$? $(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['line'])" "$W/$label.json" 2>/dev/null)" \
    | tee -a "$OUT/summary.txt"
}
for rep in 1 2; do
  bench .gpu/before "before_1run_$rep"
  bench . "after_1run_$rep"
  bench .gpu/before "before_15runs_$rep" --seeds 3 --players 5
  bench . "after_15runs_$rep" --seeds 3 --players 5
done
tar czf "$OUT/all.tgz" -C "$W" .
