"""`ttjax pretrain`'s glue: the imitation pretraining (ttjax/pretrain.py) on a rally group, written as a
rally run folder."""

from __future__ import annotations

import time
from pathlib import Path

import jax
import numpy as np

from ttjax import config
from ttjax import pretrain as pretrain_mod
from ttjax.runs import RunDir
from ttjax.trainers._rally.configs import RallyConfig
from ttjax.trainers._rally.envs import action_scale
from ttjax.trainers._rally.group import build_group, init_states, seed_keys
from ttjax.trainers._rally.loop import device_name
from ttjax.trainers._rally.policy_io import save_policy


def pretrain(config_path, overrides, out_dir) -> dict:
    """`ttjax pretrain`: imitate the scripted hitter (ttjax/pretrain.py) with the config's policy,
    env and `pretrain:` section; writes a rally run folder that `init_from:` starts BGS from, plus
    metrics.csv (one row per DAgger round), a PNG and summary.json."""
    file = str(config_path)
    cfg = config.load(RallyConfig, config_path, overrides)
    group = build_group(cfg, cfg.player, cfg.learner, file)
    out_dir = Path(out_dir)
    run = RunDir(out_dir)
    keys = seed_keys([cfg.seed])
    theta0 = init_states(group, [cfg.seed]).theta[0]

    def evaluate(theta, norm, key):
        del key  # the trainer's own evaluation throws, as `ttjax train` uses for this seed
        out = group.evaluate(theta[None], jax.tree_util.tree_map(lambda x: x[None], norm), keys["eval"])
        return {k: v[0] for k, v in out.items()}

    t0 = time.perf_counter()
    theta, norm, history = pretrain_mod.run(cfg.pretrain, group.env, group.flat, theta0, group.es_cfg.horizon,
                                            action_scale(group.env), cfg.policy.obs_clip, evaluate,
                                            log=lambda row: run.log(row, step_key="round"))
    wall = time.perf_counter() - t0
    save_policy(out_dir, cfg, theta, norm, 0, wall)
    np.save(out_dir / "theta.npy", np.asarray(theta))
    run.learning_curve("round", ["eval_hit_rate", "eval_return_rate", "fit_mse"],
                       title=f"imitation of the scripted hitter on {cfg.player} (DAgger rounds)")
    last = history[-1]
    summary = {"algo": "dagger_scripted", "player": cfg.player, "seed": cfg.seed, "updates": 0,
               "rounds": cfg.pretrain.rounds, "samples": last["samples"],
               "env_steps": int(sum(cfg.pretrain.episodes * group.es_cfg.horizon for _ in history)),
               "wall_s": wall, "eval": {"hit_rate": last["eval_hit_rate"], "return_rate": last["eval_return_rate"],
                                        "mean_sparse_reward": last["eval_mean_sparse_reward"],
                                        "mean_return": last["eval_mean_return"], "episodes": group.eval_episodes},
               "policy": cfg.policy.kind, "n_params": group.flat.dim, "speed": group.speed, "device": device_name()}
    run.summary(summary)
    run.close()
    return summary
