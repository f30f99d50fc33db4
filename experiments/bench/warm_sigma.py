"""How sharp is a policy's optimum under BGS's parameter perturbations?

BGS climbs the Gaussian-smoothed objective E[R(theta + sigma eps)]. For a policy from a run folder
(e.g. the imitation warm start) this evaluates K perturbed copies at each sigma on the trainer's
C.1 evaluation throws (the same throws for every copy) and reports the mean hit/return rates and
shaped return: where they fall far below sigma = 0, the first BGS updates see mostly noise.

  python experiments/bench/warm_sigma.py RUN_DIR [--sigmas 0,0.005,0.01,0.025] [--copies 16] [--episodes 50]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--sigmas", default="0,0.005,0.01,0.025")
    ap.add_argument("--copies", type=int, default=16)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ttjax import eval as ev
    from ttjax.trainers import rally

    cfg, theta, norm, _ = ev.load_run(args.run_dir)
    cfg = dataclasses.replace(cfg, eval_episodes=args.episodes)
    group = rally.build_group(cfg, cfg.player, cfg.learner, args.run_dir)
    key_eval = rally.seed_keys([cfg.seed])["eval"][0]
    k = args.copies
    norms = jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (k, *jnp.shape(x))), norm)
    keys = jnp.broadcast_to(key_eval, (k, *key_eval.shape))
    eps = jax.random.normal(jax.random.PRNGKey(7), (k, theta.shape[0]))
    t0 = time.perf_counter()
    rows = []
    for s in (float(x) for x in args.sigmas.split(",")):
        out = jax.device_get(group.evaluate(theta[None] + s * eps, norms, keys))
        row = {"sigma": s, "perturbation_norm": float(s * np.linalg.norm(eps, axis=1).mean()),
               **{f"{m}_mean": float(np.mean(out[m])) for m in ("hit_rate", "return_rate", "mean_return")},
               "hit_rate_min_max": [float(np.min(out["hit_rate"])), float(np.max(out["hit_rate"]))]}
        rows.append(row)
        print(json.dumps(row), flush=True)
    res = {"run_dir": args.run_dir, "device": f"{jax.devices()[0].platform}, {os.cpu_count()} cores",
           "theta_norm": float(np.linalg.norm(theta)), "copies": k, "episodes": args.episodes, "rows": rows,
           "wall_s": time.perf_counter() - t0}
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
