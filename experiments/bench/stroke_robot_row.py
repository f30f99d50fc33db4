"""Table 4's best row (TD3 + argmax + 3-D Q) with the `robot` racket: the 8-DOF robot executes
each stroke (IK under the joint limits, joint speeds under qd_max, chain kinematics), then
the final agents are scored on the full 1000-ball evaluation set.

    python experiments/bench/stroke_robot_row.py --out DIR [--seeds 1] [--eval-episodes 100] [--epochs 100]

Training is the full Table 3 protocol (100 epochs x 100 episodes); only the per-epoch
evaluation may be cut to `--eval-episodes` balls (the first of the 1000) to fit a CPU budget;
the final numbers are always on all 1000. Writes DIR/robot_row.json (+ the run folder).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import time
from pathlib import Path

import jax
import numpy as np


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True)
    p.add_argument("--seeds", type=int, default=1)
    p.add_argument("--eval-episodes", type=int, default=1000, help="per-epoch evaluation balls")
    p.add_argument("--epochs", type=int, default=None)
    args = p.parse_args(argv)

    from ttjax.trainers import stroke as trainer

    cfg = trainer.load_config(Path(__file__).resolve().parents[1] / "stroke_td3.yaml")
    algo = dataclasses.replace(cfg.algo, eval_episodes=args.eval_episodes,
                               **({"epochs": args.epochs} if args.epochs else {}))
    cfg = dataclasses.replace(cfg, seeds=args.seeds, algo=algo,
                              env=dataclasses.replace(cfg.env, racket_mode="robot"))
    out = Path(args.out)
    load0 = list(os.getloadavg())
    t = time.perf_counter()
    summary = trainer.run(cfg, out / "run")
    wall = time.perf_counter() - t
    env, eval_env = trainer.envs_for(cfg)
    state, _ = trainer.load_agent(out / "run", cfg, env)
    full_cfg = dataclasses.replace(cfg, algo=dataclasses.replace(cfg.algo, eval_episodes=1000))
    per_seed = []
    for i in range(cfg.seeds):
        m = trainer.evaluate_agent(jax.tree.map(lambda x: x[i], state), full_cfg, eval_env)
        per_seed.append({k: m[k] for k in ("eps_d_cm", "eps_h_cm", "success_rate", "infeasible", "miss",
                                           "net_hit", "own_side", "long_or_wide")})
    res = {"algo": cfg.algo.name, "racket_mode": "robot", "seeds": cfg.seeds,
           "per_epoch_eval_balls": args.eval_episodes, "final_eval_balls": 1000,
           "eps_d_cm": float(np.mean([s["eps_d_cm"] for s in per_seed])),
           "eps_h_cm": float(np.mean([s["eps_h_cm"] for s in per_seed])),
           "success_rate": float(np.mean([s["success_rate"] for s in per_seed])),
           "per_seed": per_seed, "wall_s": wall, "compile_s": summary["compile_s"],
           "device": summary["device"], "load_average_before": load0,
           "load_average_after": list(os.getloadavg())}
    (out / "robot_row.json").write_text(json.dumps(res, indent=2) + "\n")
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
