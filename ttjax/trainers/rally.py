"""The rally task's trainer: BGS or ARS on the i-S2R rally env, checkpoints, resume, the C.1
evaluation, and sweeps over players x learners with the seeds of each vmapped in one training.

`train` follows ttjax/trainers/__init__.py. One code path for both: `train_group` trains a batch
of seeds of one (player, learner), or of players x seeds, as one jitted update of all its runs
(on one device `es.make_lanes_update`: every run's episodes in one batch; over a mesh a vmap of
the one-run update); `train` is a group of one seed.

One job per module, in ttjax/trainers/_rally/: `configs` (the YAML schemas), `envs` (env import,
build, sizes, action scale), `group` (a compiled batch of runs and their initial states),
`players` (players x seeds in one compiled update), `policy_io` (a run folder's policy: load
without an env, save, warm start), `resume`, `loop` (the updates: logging, checkpoints,
evaluation), `pretrain_run` (`ttjax pretrain`'s glue) and `sweep` (its table and figure). This
module holds `train` and names the task's public functions.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ttjax import config
from ttjax.errors import InputError
from ttjax.runs import RunDir, write_json
# The task's public names (other modules import them from here); each is defined once, in _rally/.
from ttjax.trainers._rally.configs import RallyConfig, SweepConfig, TrainSpeed, algo_of, config_dict  # noqa: F401
from ttjax.trainers._rally.envs import action_scale, import_env_class, make_env, policy_spaces  # noqa: F401
from ttjax.trainers._rally.group import Group, build_group, init_states, learner_parts, seed_keys, speed_used  # noqa: F401
from ttjax.trainers._rally.loop import RunLog, device_name, evaluate_runs, train_batch, train_group  # noqa: F401
from ttjax.trainers._rally.players import build_player_batch  # noqa: F401
from ttjax.trainers._rally.policy_io import check_run_folder, load_flat_policy, load_policy, save_policy, warm_start  # noqa: F401
from ttjax.trainers._rally.pretrain_run import pretrain  # noqa: F401
from ttjax.trainers._rally.resume import check_resume, prepare_out  # noqa: F401
from ttjax.trainers._rally.sweep import sweep, sweep_figure, sweep_markdown  # noqa: F401

CONFIG = RallyConfig

__all__ = ["CONFIG", "Group", "RallyConfig", "RunLog", "SweepConfig", "TrainSpeed", "action_scale", "algo_of",
           "build_group", "build_player_batch", "check_resume", "check_run_folder", "config_dict", "device_name", "evaluate_runs",
           "import_env_class", "init_states", "learner_parts", "load_policy", "make_env", "policy_spaces", "pretrain",
           "load_flat_policy", "save_policy", "seed_keys", "speed_used", "sweep", "sweep_figure", "sweep_markdown", "train", "train_batch",
           "train_group", "warm_start"]


def train(config_path, overrides, out_dir, resume=None) -> dict:
    from ttjax.checkpoint import Checkpointer

    file = str(config_path)
    cfg = config.load(RallyConfig, config_path, overrides)
    out_dir = Path(out_dir)
    resume = Path(resume) if resume is not None else None
    if resume is not None and not (resume / "checkpoints").is_dir():
        raise InputError("no checkpoints to resume from", file=str(resume / "checkpoints"))
    if cfg.init_from:                      # the warm start's folder, before the env is built
        check_run_folder(cfg.init_from, file)
    group = build_group(cfg, cfg.player, cfg.learner, file)  # env/config errors before any output
    cfg_dict = config_dict(cfg)
    seeds = [cfg.seed]
    state = init_states(group, seeds, cfg.init_from, file)
    meta = {"config": cfg_dict, "seeds": seeds, "update": 0, "wall_s": 0.0}
    if resume is not None:
        saved_state, saved_meta = Checkpointer(resume, must_exist=True).restore(state)
        check_resume(cfg_dict, saved_meta["config"], int(saved_meta["update"]), file)
        state, meta = saved_state, {**saved_meta, "config": cfg_dict}
    prepare_out(out_dir, resume)
    run = RunDir(out_dir, resume=resume is not None)
    if resume is not None:
        run.truncate("update", int(meta["update"]))
    ckpt = Checkpointer(out_dir)
    write_json(out_dir / "config.json", cfg_dict)
    if "eval_initial" not in meta:  # the same 50 episodes before and after: the run's effect
        meta["eval_initial"] = evaluate_runs(group, state, seeds)[0]
    state, meta = train_group(cfg, group, seeds, run, ckpt, state, meta)
    ev = evaluate_runs(group, state, seeds)[0]
    np.save(out_dir / "theta.npy", np.asarray(state.theta[0]))
    run.learning_curve("update", ["return_mean", "eval_mean_sparse_reward", "fault_frac"],
                       title=f"{algo_of(cfg.learner.preset)} on {cfg.player}, seed {cfg.seed}")
    summary = {"algo": algo_of(cfg.learner.preset), "player": cfg.player, "seed": cfg.seed,
               "updates": cfg.updates, "env_steps": cfg.updates * group.es_cfg.env_steps_per_update,
               "wall_s": meta["wall_s"],
               "eval": {"hit_rate": ev["hit_rate"], "return_rate": ev["return_rate"],
                        "mean_sparse_reward": ev["mean_sparse_reward"], "episodes": group.eval_episodes,
                        "mean_return": ev["mean_return"], "fault_rate": ev["fault_rate"]},
               "eval_initial": meta["eval_initial"],
               "preset": cfg.learner.preset, "policy": cfg.policy.kind, "n_params": group.flat.dim,
               "init_from": cfg.init_from or None,
               "speed": group.speed,
               "device": device_name()}
    run.summary(summary)
    run.close()
    ckpt.close()
    return summary
