#!/usr/bin/env bash
# One lent-GPU call: BGS from the imitation warm start (paper-size update, one seed), then BGS
# against ARS at a fifth of the population, 3 seeds each vmapped, from the warm start and from
# scratch. Outputs tarred under $OUT. Run from the repo root after the wheel install line.
#   DEADLINE=s (warm runs stop by then, counted from the script's start; the call's limit less the tar)
#   STAGE=warm|sweeps|both|bench+warm|ab+warm (bench: the paper-size update and 15 runs, JSON under $OUT;
#   ab: the same from the trained policy in runs/warm_bgs, default / --no-group / --unroll-impacts)  UPDATES=N T=s SIGMAS="s1 s2" (warm runs)  SWEEP_UPDATES=N TS=s (each sweep)  (see experiments/rally_oracle_warm.yaml, sweep_bgs_vs_ars_small.yaml)
set -u -o pipefail
OUT=${OUT:-runs/gpu}; mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.cache/jax}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
STAGE=${STAGE:-warm}
if [ "$STAGE" = bench+warm ]; then
  # the paper-size update, one run and 15 (5 players x 3 seeds), with the default single compaction
  # at 1/8 and with six halvings (--compact 2:6)
  for c in default 2:6; do
    for runs in "1 1" "3 5"; do
      set -- $runs; tag=${c/:/_}_$(( $1 * $2 ))runs; opt=(); [ "$c" != default ] && opt=(--compact "$c")
      python3 experiments/bench/bgs_update.py --mode servo --kinematics chain --seeds $1 --players $2 \
          --updates $([ $1 = 1 ] && echo 5 || echo 3) "${opt[@]}" --json \
          > "$OUT/bgs_update_$tag.json" 2> "$OUT/bgs_update_$tag.err"
      python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(d['compact'], d['line'], 'max steps', max(d['episode_steps_max']))" "$OUT/bgs_update_$tag.json"
    done
  done
  STAGE=warm
fi
if [ "$STAGE" = ab+warm ]; then
  # the update from the trained policy (runs/warm_bgs), one run and 15, A/B of the session-20 knobs:
  # default (repeats grouped, contact loop rolled), --no-group, --unroll-impacts; JSON under $OUT
  for v in default no-group unroll-impacts; do
    for runs in "1 1" "3 5"; do
      set -- $runs; tag=${v}_$(( $1 * $2 ))runs; opt=(); [ "$v" != default ] && opt=(--$v)
      python3 experiments/bench/bgs_update.py --mode servo --kinematics chain --seeds $1 --players $2 \
          --updates 5 --init-from runs/warm_bgs "${opt[@]}" --json > "$OUT/bgs_update_$tag.json" 2> /tmp/bgs_update_$tag.err \
          || tail -3 /tmp/bgs_update_$tag.err
      python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], d['line'], 'compile', d['compile_s'])" "$OUT/bgs_update_$tag.json" $tag
    done
  done
  STAGE=warm
fi
if [ "$STAGE" = warm ] || [ "$STAGE" = both ]; then
  # SIGMAS="0.005 0.01": one run per perturbation std (runs/warm_bgs_s<sigma>); empty: the config's (0.005 since session 7; runs/warm_bgs)
  for sigma in ${SIGMAS:-preset}; do
    run=runs/warm_bgs; extra=()
    [ "$sigma" != preset ] && { run=runs/warm_bgs_s$sigma; extra=(--set learner.sigma=$sigma); }
    t=${T:-420}; [ -n "${DEADLINE:-}" ] && t=$(( DEADLINE - SECONDS < t ? DEADLINE - SECONDS : t ))
    timeout $t python3 -m ttjax.cli train experiments/rally_oracle_warm.yaml \
        --set updates=${UPDATES:-2000} "${extra[@]}" --out $run ${RESUME:+--resume $run} 2>&1 \
        | grep -v -i warp | awk 'NR%10==1' | tail -n 12
    # the last checkpoints (976 parameters + normaliser, a few kB) travel back so a later call can --resume
    tar czf "$OUT/$(basename $run).tgz" --exclude=tb $run
  done
fi
if [ "$STAGE" = sweeps ] || [ "$STAGE" = both ]; then
  for init in scratch warm; do
    extra=(); [ "$init" = warm ] && extra=(--set init_from=experiments/results/pretrain_long)
    timeout ${TS:-200} python3 -m ttjax.cli sweep experiments/sweep_bgs_vs_ars_small.yaml \
        --set updates=${SWEEP_UPDATES:-1500} "${extra[@]}" --out runs/bgs_vs_ars_$init 2>&1 \
        | grep -v -i warp | awk 'NR%20==1' | tail -n 20
    tar czf "$OUT/bgs_vs_ars_$init.tgz" --exclude=tb --exclude=checkpoints runs/bgs_vs_ars_$init
  done
fi
