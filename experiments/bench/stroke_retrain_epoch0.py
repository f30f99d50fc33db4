"""Sec. 4.3 retraining, epoch 0: the pretrained agents of a table4 folder's best row evaluated on
the changed racket (retraining_racket) and on the original one, before any retraining.

    python experiments/bench/stroke_retrain_epoch0.py --table4 experiments/results/table4
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import jax


def main(argv=None) -> int:
    from envs.stroke import tables
    from ttjax.runs import write_json
    from ttjax.trainers import stroke as trainer

    p = argparse.ArgumentParser()
    p.add_argument("--table4", required=True)
    p.add_argument("--row", default="td3_argmax_3dqvalue")
    p.add_argument("--out", default=None, help="JSON (default: TABLE4/retrain_epoch0.json)")
    args = p.parse_args(argv)
    run_dir = Path(args.table4) / args.row
    cfg = trainer.load_config_from_meta(run_dir)
    state, meta = trainer.load_agent(run_dir, cfg, trainer.envs_for(cfg)[0])
    racket = tables()["retraining_racket"]
    out = {"row": args.row, "checkpoint_epoch": meta["epoch"], "racket": racket,
           "device": f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}"}
    t = time.perf_counter()
    for label, env_cfg in (("original_racket", cfg.env),
                           ("changed_racket", dataclasses.replace(cfg.env, racket_restitution=racket["restitution"],
                                                                  racket_friction=racket["friction"]))):
        c = dataclasses.replace(cfg, env=env_cfg)
        eval_env = trainer.envs_for(c)[1]
        per_seed = [trainer.evaluate_agent(jax.tree.map(lambda x: x[s], state), c, eval_env)
                    for s in range(cfg.seeds)]
        out[label] = {"per_seed": [{k: p[k] for k in ("eps_d_cm", "eps_h_cm", "success_rate")} for p in per_seed],
                      **{k: sum(p[k] for p in per_seed) / len(per_seed) for k in ("eps_d_cm", "eps_h_cm", "success_rate")}}
        print(label, {k: round(out[label][k], 4) for k in ("eps_d_cm", "eps_h_cm", "success_rate")}, flush=True)
    out["wall_s"] = time.perf_counter() - t
    write_json(args.out or Path(args.table4) / "retrain_epoch0.json", out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
