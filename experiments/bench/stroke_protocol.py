"""Timing of seed 001's full training protocol (Table 3: 100 epochs x 100 episodes, batch 512,
plus the 1000-ball evaluation after every epoch) for one seed and for seeds vmapped.

    python experiments/bench/stroke_protocol.py --json [--seeds 1,3,8] [--epochs 100] [--racket-mode ideal]

Prints (and with --json writes experiments/bench/stroke_protocol.json) compile and train
seconds per seed count with the device, and the final Eq. 18/19 metrics.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import resource
import time
from pathlib import Path

import jax
import numpy as np


def validation_metrics(cfg, state) -> list:
    """Eq. 17-19 of each seed's final agent on 1000 validation balls (training column, pool seed 7)."""
    from envs.stroke import StrokeEnv, summary_metrics
    from ttjax.learners import td3
    from ttjax.trainers.stroke import envs_for

    env, _ = envs_for(cfg)
    val_env = StrokeEnv(dataclasses.replace(env.config, pool_seed=7, pool_size=1000))
    val_states = td3.evaluation_states(val_env, jax.random.PRNGKey(7), 1000)
    ev = jax.jit(jax.vmap(lambda s: td3.evaluate(s, val_states, val_env, cfg.algo)))(state)
    return [summary_metrics(ev["r_d"][i], ev["r_h"][i], ev["success"][i]) for i in range(ev["r_d"].shape[0])]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", default="1,3")
    p.add_argument("--epochs", type=int, default=None)
    p.add_argument("--racket-mode", choices=("ideal", "robot"), default="ideal")
    p.add_argument("--algo", default="td3,1,1", help="backbone,argmax,vector_q")
    p.add_argument("--update-after", type=int, default=None,
                   help="episodes before the first update (default Spinning Up's 1000); 0 makes a "
                        "short run a proportional slice of the full protocol")
    p.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE",
                   help="a TD3Config field for every run (e.g. start_episodes=1000)")
    p.add_argument("--out", default=None, help="JSON path (default: next to this script with --json)")
    p.add_argument("--validate", action="store_true",
                   help="also score the final agents on a validation set: 1000 launched balls of the "
                        "Table 2 training column from another pool seed (for choices the seed leaves "
                        "open, so that they are not made on the evaluation balls)")
    p.add_argument("--json", action="store_true")
    args = p.parse_args(argv)

    from envs.stroke import summary_metrics
    from ttjax.learners import td3
    from ttjax.trainers.stroke import StrokeTrainConfig, envs_for

    bb, am, vq = args.algo.split(",")
    algo = td3.TD3Config(backbone=bb, argmax=am == "1", vector_q=vq == "1")
    if args.epochs:
        algo = dataclasses.replace(algo, epochs=args.epochs)
    for item in args.set:
        k, v = item.split("=", 1)
        old = getattr(algo, k)
        if isinstance(old, bool):
            v = v.lower() in ("1", "true", "yes")
        elif isinstance(old, (int, float)):
            v = type(old)(float(v))
        algo = dataclasses.replace(algo, **{k: v})
    if args.update_after is not None:
        algo = dataclasses.replace(algo, update_after=args.update_after)
    dev = jax.devices()[0]
    results = []
    for n in [int(s) for s in args.seeds.split(",")]:
        cfg = StrokeTrainConfig(seeds=n, algo=algo)
        cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, racket_mode=args.racket_mode))
        env, eval_env = envs_for(cfg)
        train = jax.jit(jax.vmap(td3.make_train(cfg.algo, env, eval_env, eval_key=jax.random.PRNGKey(cfg.eval_seed))))
        keys = jax.numpy.stack([jax.random.PRNGKey(i) for i in range(n)])
        load0 = list(__import__("os").getloadavg())
        t = time.perf_counter()
        compiled = train.lower(keys).compile()
        compile_s = time.perf_counter() - t
        t, cpu0 = time.perf_counter(), resource.getrusage(resource.RUSAGE_SELF)
        state, rows = compiled(keys)
        jax.block_until_ready(rows)
        train_s = time.perf_counter() - t
        cpu1 = resource.getrusage(resource.RUSAGE_SELF)
        # CPU seconds of this process: on a shared machine the wall time also counts others' load
        cpu_s = (cpu1.ru_utime - cpu0.ru_utime) + (cpu1.ru_stime - cpu0.ru_stime)
        final = [summary_metrics(rows["eval_r_d"][s, -1], rows["eval_r_h"][s, -1], rows["eval_success"][s, -1])
                 for s in range(n)]
        if args.validate:
            final_val = validation_metrics(cfg, state)
        res = {"seeds": n, "load_average_before": load0, "compile_s": compile_s, "train_s": train_s, "train_cpu_s": cpu_s,
               "train_s_per_seed": train_s / n,
               "episodes_per_seed": int(np.asarray(state.episodes)[0]), "updates_per_seed": int(np.asarray(state.updates)[0]),
               "eval_balls_per_epoch": cfg.algo.eval_episodes, "epochs": cfg.algo.epochs, "final": final}
        if args.validate:
            res["validation"] = final_val
        print(json.dumps(res), flush=True)
        results.append(res)
    out = {"device": f"{dev.platform}: {dev.device_kind}", "algo": algo.name, "racket_mode": args.racket_mode,
           "set": args.set, "load_average_at_end": list(__import__("os").getloadavg()), "results": results}
    if args.json or args.out:
        path = Path(args.out) if args.out else Path(__file__).with_suffix(".json")
        path.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
