"""Does a warm-start policy survive BGS's observation statistics?

BGS merges the moments of its own (perturbed) rollouts into the ObsNorm after every update; at
the seed's update size (1.2M env steps) the pretrain's normaliser is replaced within one update.
This bench evaluates a `ttjax pretrain` run folder on the trainer's C.1 evaluation throws twice:
with its saved normaliser, and with the normaliser replaced by the moments of the policy's own
rollouts (action noise as a stand-in for the perturbations). A large drop between the two is the
shift that cost the first warm start half its hits after one BGS update.

  python experiments/bench/pretrain_normshift.py RUN_DIR [--episodes 256] [--noise 0.05] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--episodes", type=int, default=256, help="own rollouts whose moments replace the normaliser")
    ap.add_argument("--noise", type=float, default=0.05, help="action noise of those rollouts (x qd_max)")
    ap.add_argument("--json", default=None, help="write the result here")
    args = ap.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    import jax
    import numpy as np

    from ttjax import eval as ev
    from ttjax import pretrain
    from ttjax.trainers import rally

    d = Path(args.run_dir)
    cfg, theta, norm, _ = ev.load_run(d)
    group = rally.build_group(cfg, cfg.player, cfg.learner, str(d))
    keys = rally.seed_keys([cfg.seed])

    def evaluate(norm_):
        out = group.evaluate(theta[None], jax.tree_util.tree_map(lambda x: x[None], norm_), keys["eval"])
        return {k: float(v[0]) for k, v in jax.device_get(out).items()}

    t0 = time.perf_counter()
    saved = evaluate(norm)
    collect = pretrain.make_collect(group.env, group.flat, group.es_cfg.horizon, rally.action_scale(group.env),
                                    cfg.policy.obs_clip)
    obs, _, alive, hit, valid = jax.device_get(
        collect(theta, norm, jax.random.split(jax.random.PRNGKey(123), args.episodes), 0.0, args.noise))
    keep = (alive > 0) & valid[:, None]
    own = pretrain.norm_from_data(obs[keep], np.ones(int(keep.sum())))
    shifted = evaluate(own)
    std_ratio = np.sqrt(np.asarray(own.var) / np.maximum(np.asarray(norm.var), 1e-12))
    res = {"run_dir": str(d), "device": f"{jax.devices()[0].platform}, {os.cpu_count()} cores",
           "saved_norm": saved, "own_rollout_norm": shifted, "own_rollout_hit_rate": float(hit[valid].mean()),
           "std_ratio_min_median_max": [float(std_ratio.min()), float(np.median(std_ratio)), float(std_ratio.max())],
           "wall_s": time.perf_counter() - t0}
    print(json.dumps(res, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
