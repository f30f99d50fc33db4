"""A rally run folder's policy: checked, loaded (no env built), saved, and used as a warm start."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import jax
from jax.flatten_util import ravel_pytree

from ttjax import config, policies
from ttjax.errors import InputError, read_json
from ttjax.learners import es
from ttjax.runs import write_json
from ttjax.trainers._rally.configs import RallyConfig, config_dict
from ttjax.trainers._rally.envs import policy_spaces

if TYPE_CHECKING:
    from ttjax.trainers._rally.group import Group


def check_run_folder(run_dir: str, file: str | None = None, field: str = "init_from") -> Path:
    """`run_dir` as a Path if it is a rally run folder (config.json + checkpoints/), else one InputError."""
    from ttjax.checkpoint import Checkpointer

    d = Path(run_dir)
    if not (d / "config.json").is_file() or not (d / "checkpoints").is_dir():
        raise InputError(f"{run_dir!r} is not a rally run folder (config.json + checkpoints/)", file=file,
                         field=field)
    ckpt = Checkpointer(d, must_exist=True)
    try:
        ckpt.meta()                         # an empty or broken checkpoint: one error, before any build
    finally:
        ckpt.close()
    return d


def warm_start(run_dir: str, group: Group, file: str | None = None):
    """(theta (d,), ObsNorm) of the policy in a rally run folder, checked against this group's policy."""
    d = check_run_folder(run_dir, file)
    params, saved_cfg, norm = load_policy(d)
    theta = ravel_pytree(params)[0]
    want = jax.eval_shape(group.policy.init, jax.random.PRNGKey(0))
    same = jax.tree_util.tree_structure(params) == jax.tree_util.tree_structure(want) and all(
        a.shape == b.shape for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(want)))
    if not same:
        raise InputError(f"its policy ({saved_cfg.get('policy', {}).get('kind')}, {theta.shape[0]} parameters) "
                         f"is not this config's ({group.flat.dim} parameters)", file=file, field="init_from")
    return theta, norm


def load_policy(run_dir) -> tuple[dict, dict, policies.ObsNorm]:
    """(params pytree, config dict, obs normalizer) of a finished or checkpointed rally run. The
    policy is rebuilt from the config and the env class's sizes: no env is built or compiled."""
    flat, theta, norm, _, cfg_dict = load_flat_policy(run_dir)
    return flat.unravel(theta), cfg_dict, norm


def load_flat_policy(run_dir) -> tuple[policies.FlatPolicy, jax.Array, policies.ObsNorm, RallyConfig, dict]:
    """(FlatPolicy, theta (d,), obs normalizer, RallyConfig, config dict) of a rally run (load_policy's)."""
    from ttjax.checkpoint import Checkpointer

    run_dir = Path(run_dir)
    file = str(run_dir / "config.json")
    cfg_dict = read_json(run_dir / "config.json", what="run config")
    if not isinstance(cfg_dict, dict):
        raise InputError("top level must be a JSON object (a rally run's config)", file=file, line=1)
    cfg = config.from_dict(RallyConfig, cfg_dict, file=file)
    ckpt = Checkpointer(run_dir, must_exist=True)
    try:
        ckpt.meta()                 # a missing or unreadable checkpoint is refused before anything is built
        obs_shape, n_act = policy_spaces(cfg, file)
        flat = policies.flat(policies.make(cfg.policy, obs_shape, n_act), jax.random.PRNGKey(0))
        one = es.Strategy(cfg.learner.resolved()).init(jax.random.PRNGKey(0), flat.theta0, obs_shape[-1])
        state, _ = ckpt.restore(jax.tree_util.tree_map(lambda x: x[None], one))    # a run of one seed
    finally:
        ckpt.close()
    norm = jax.tree_util.tree_map(lambda x: x[0], state.obs_norm)
    return flat, state.theta[0], norm, cfg, cfg_dict


def save_policy(out_dir: Path, cfg: RallyConfig, theta, obs_norm, update: int, wall_s: float = 0.0) -> Path:
    """A rally run folder (config.json + one checkpoint) holding one policy: what `load_policy`,
    `init_from`, `ttjax eval` and `ttjax export` read."""
    from ttjax.checkpoint import Checkpointer

    state = es.Strategy(cfg.learner.resolved()).init(jax.random.PRNGKey(0), theta, int(obs_norm.mean.shape[-1]))
    state = state.replace(obs_norm=obs_norm)
    cfg_dict = config_dict(cfg)
    ckpt = Checkpointer(out_dir)
    ckpt.save(update, jax.tree_util.tree_map(lambda x: x[None], state),
              {"config": cfg_dict, "seeds": [cfg.seed], "update": update, "wall_s": wall_s})
    ckpt.close()
    write_json(Path(out_dir) / "config.json", cfg_dict)
    return Path(out_dir)
