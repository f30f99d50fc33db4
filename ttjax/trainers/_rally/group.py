"""A compiled (player, learner) training over a batch of seeds: its update and evaluation, and its
runs' initial states."""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
from jax.flatten_util import ravel_pytree

from ttjax import config, distributed, policies
from ttjax.learners import es
from ttjax.trainers._rally.configs import RallyConfig
from ttjax.trainers._rally.envs import action_scale, make_env
from ttjax.trainers._rally.policy_io import warm_start


@dataclasses.dataclass
class Group:
    """Compiled pieces of one (player, learner) training over a batch of seeds."""

    env: Any
    policy: policies.Policy
    flat: policies.FlatPolicy
    es_cfg: es.ESConfig
    update: Any          # jitted: (states, train_keys) -> (states, metrics), a leading run axis
    evaluate: Any        # jit(vmap(evaluate)): (theta, obs_norm, eval_keys) -> dict
    eval_episodes: int
    speed: dict = dataclasses.field(default_factory=dict)   # the speed switches it was built with (speed_used)


def speed_used(cfg: RallyConfig, env, es_cfg: es.ESConfig, mesh) -> dict:
    """The speed switches of a group, by config section, for summary.json: `speed`, `learner.speed`,
    `env.speed` (where the env's config has one) as set, and `resolved`: what they came to on this
    backend (`lanes_one_batch` is off over a mesh, where no batch is compacted either;
    `chain_products` "auto" is the backend's rule)."""
    from ttjax.robot import resolve_products

    out = {"speed": config.to_dict(cfg.speed), "learner.speed": config.to_dict(es_cfg.speed)}
    resolved = {"lanes_one_batch": mesh is None and cfg.speed.lanes_one_batch}
    env_speed = getattr(getattr(env, "config", None), "speed", None)
    if dataclasses.is_dataclass(env_speed):
        out["env.speed"] = config.to_dict(env_speed)
        if hasattr(env_speed, "chain_products"):
            resolved["chain_products"] = resolve_products(env_speed.chain_products)
    out["resolved"] = resolved
    return out


def learner_parts(cfg: RallyConfig, env, learner: es.ESConfig):
    """Policy, its flat view, resolved ES config, action scale, metric names, eval episodes."""
    pol = policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size))
    fp = policies.flat(pol, jax.random.PRNGKey(0))
    es_cfg = learner.resolved()
    scale = action_scale(env)
    keys = es.EnvKeys(cfg.fault_metric, cfg.sparse_metric)
    n_eval = cfg.eval_episodes or int(es.evaluation_protocol()["episodes"])
    return pol, fp, es_cfg, scale, keys, n_eval


def build_group(cfg: RallyConfig, player: str, learner: es.ESConfig, file: str | None = None) -> Group:
    env = make_env(cfg, player, file)
    pol, fp, es_cfg, scale, keys, n_eval = learner_parts(cfg, env, learner)
    mesh = distributed.mesh_for(es_cfg.n_directions)
    if mesh is None and cfg.speed.lanes_one_batch:
        update = es.make_lanes_update(env, fp, es_cfg, scale, cfg.policy.obs_clip, keys)
    else:
        update = jax.vmap(es.make_update(env, fp, es_cfg, scale, cfg.policy.obs_clip, keys, mesh))
    evaluate = es.make_evaluate(env, fp, es_cfg.horizon, scale, n_eval, cfg.policy.obs_clip,
                                es_cfg.obs_norm, keys)
    return Group(env, pol, fp, es_cfg, jax.jit(update), jax.jit(jax.vmap(evaluate)), n_eval,
                 speed_used(cfg, env, es_cfg, mesh))


def seed_keys(seeds) -> dict[str, jax.Array]:
    """Per seed: the policy-init, training and evaluation keys (fixed by the seed alone)."""
    ks = jnp.stack([jax.random.split(jax.random.PRNGKey(int(s)), 3) for s in seeds])
    return {"init": ks[:, 0], "train": ks[:, 1], "eval": ks[:, 2]}


def init_states(group: Group, seeds, init_from: str = "", file: str | None = None) -> es.ESState:
    """Per seed: the policy's random init, or (init_from) the policy of that run folder."""
    keys = seed_keys(seeds)
    strategy = es.Strategy(group.es_cfg)
    theta0 = jax.vmap(lambda k: ravel_pytree(group.policy.init(k))[0])(keys["init"])
    states = jax.vmap(lambda k, th: strategy.init(k, th, group.flat.obs_shape[-1]))(keys["init"], theta0)
    if not init_from:
        return states
    theta, norm = warm_start(init_from, group, file)
    n = len(seeds)
    return states.replace(theta=jnp.broadcast_to(theta, states.theta.shape),
                          obs_norm=jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n, *jnp.shape(x))), norm))
