#!/usr/bin/env bash
# One lent-GPU call: BGS from the imitation warm start (paper-size update, one seed), then BGS
# against ARS at a fifth of the population, 3 seeds each vmapped, from the warm start and from
# scratch. Outputs tarred under $OUT. Run from the repo root after the wheel install line.
#   DEADLINE=s (warm runs stop by then, counted from the script's start; the call's limit less the tar)
#   STAGE=warm|sweeps|both|bench+warm|ab+warm|prof|lanes+sweeps (lanes+sweeps: 1 and 15 runs from runs/warm_bgs, with and without --chain-matmul, then the sweeps (NEXT=none: not); prof: profile and compaction variants from runs/warm_bgs, see below; bench: the paper-size update and 15 runs, JSON under $OUT;
#   ab: the same from the trained policy in runs/warm_bgs, default / --no-group / --unroll-impacts)  UPDATES=N T=s SIGMAS="s1 s2" (warm runs)  SWEEP_UPDATES=N TS=s (each sweep) SWEEP_CONFIG=yaml (default the fifth-size sweep_bgs_vs_ars_small.yaml; sweep_bgs_vs_ars.yaml is Table 3 size) INITS="scratch warm"  (see experiments/rally_oracle_warm.yaml, sweep_bgs_vs_ars_small.yaml)
set -u -o pipefail
OUT=${OUT:-runs/gpu}; mkdir -p "$OUT" runs
export PYTHONUNBUFFERED=1 JAX_COMPILATION_CACHE_DIR=${JAX_COMPILATION_CACHE_DIR:-$PWD/.cache/jax}
nvidia-smi --query-gpu=name,memory.total --format=csv,noheader | tee "$OUT/gpu.txt"
STAGE=${STAGE:-warm}
bench_update() {
  # TAG SEEDS PLAYERS UPDATES [bgs_update.py options]: the paper-size update (servo, chain), JSON to
  # $OUT/bgs_update_TAG.json (its stderr in /tmp: $OUT returns a few files only), one line printed
  local tag=$1 seeds=$2 players=$3 updates=$4; shift 4
  python3 experiments/bench/bgs_update.py --mode servo --kinematics chain --seeds "$seeds" --players "$players" \
      --updates "$updates" "$@" --json > "$OUT/bgs_update_$tag.json" 2> "/tmp/bgs_update_$tag.err" \
      || tail -3 "/tmp/bgs_update_$tag.err"
  python3 -c "import json,sys; d=json.load(open(sys.argv[1])); print(sys.argv[2], d['line'], 'compile', d['compile_s'], 'max steps', max(d['episode_steps_max']))" \
      "$OUT/bgs_update_$tag.json" "$tag"
}
if [ "$STAGE" = bench+warm ]; then
  # one run and 15 (5 players x 3 seeds), with the default single compaction at 1/8 and with six
  # halvings (--compact 2:6)
  for c in default 2:6; do
    opt=(); [ "$c" != default ] && opt=(--compact "$c")
    bench_update "${c/:/_}_1runs" 1 1 5 "${opt[@]}"
    bench_update "${c/:/_}_15runs" 3 5 3 "${opt[@]}"
  done
  STAGE=warm
fi
if [ "$STAGE" = ab+warm ]; then
  # the same from the trained policy (runs/warm_bgs), A/B of the session-20 knobs: default (repeats
  # grouped, contact loop rolled), --no-group, --unroll-impacts
  for v in default no-group unroll-impacts; do
    opt=(--init-from runs/warm_bgs); [ "$v" != default ] && opt+=(--$v)
    bench_update "${v}_1runs" 1 1 5 "${opt[@]}"
    bench_update "${v}_15runs" 3 5 5 "${opt[@]}"
  done
  STAGE=warm
fi
if [ "$STAGE" = lanes+sweeps ]; then
  # from the trained policy (runs/warm_bgs): one run and 15 with the defaults, then the sweeps
  bench_update "default_1runs" 1 1 5 --init-from runs/warm_bgs
  bench_update "default_15runs" 3 5 5 --init-from runs/warm_bgs
  bench_update "chain-matmul_15runs" 3 5 5 --init-from runs/warm_bgs --chain-matmul
  bench_update "chain-matmul_1runs" 1 1 5 --init-from runs/warm_bgs --chain-matmul
  STAGE=${NEXT:-sweeps}
fi
if [ "$STAGE" = prof ]; then
  # from the trained policy (runs/warm_bgs): the runs' episodes in one batch (default) against the
  # vmap of the one-run update, compaction variants, then 15 runs profiled (kernel summary in the
  # JSON, the update's optimised HLO tarred so the fusion names can be read)
  for v in default vmap-lanes; do
    opt=(--init-from runs/warm_bgs); [ "$v" != default ] && opt+=(--$v)
    bench_update "${v}_1runs" 1 1 5 "${opt[@]}"
    bench_update "${v}_15runs" 3 5 5 "${opt[@]}"
  done
  for c in 8:2 4:2; do bench_update "c${c/:/_}_15runs" 3 5 5 --init-from runs/warm_bgs --compact $c; done
  bench_update "c4_2_1runs" 1 1 5 --init-from runs/warm_bgs --compact 4:2
  XLA_FLAGS="--xla_dump_to=/tmp/hlo --xla_dump_hlo_as_text --xla_dump_hlo_module_re=.*update.*" \
      bench_update default_15runs_prof 3 5 5 --init-from runs/warm_bgs --profile /tmp/prof
  # one file back ($OUT returns a few files only): the JSONs and the HLO
  (cd "$OUT" && tar czf prof.tgz bgs_update_*.json -C /tmp/hlo $(cd /tmp/hlo && ls | grep after_optimizations.txt) \
      && rm bgs_update_*.json)
  STAGE=none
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
  for init in ${INITS:-scratch warm}; do
    extra=(); [ "$init" = warm ] && extra=(--set init_from=experiments/results/pretrain_long)
    timeout ${TS:-200} python3 -m ttjax.cli sweep ${SWEEP_CONFIG:-experiments/sweep_bgs_vs_ars_small.yaml} \
        --set updates=${SWEEP_UPDATES:-1500} "${extra[@]}" --out runs/bgs_vs_ars_$init 2>&1 \
        | grep -v -i warp | awk 'NR%20==1' | tail -n 20
    tar czf "$OUT/bgs_vs_ars_$init.tgz" --exclude=tb --exclude=checkpoints runs/bgs_vs_ars_$init
  done
fi
