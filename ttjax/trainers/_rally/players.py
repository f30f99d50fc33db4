"""Player batching: the players of a sweep in one compiled update, their throw boxes a batched input."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax import distributed
from ttjax.learners import es
from ttjax.trainers._rally.configs import RallyConfig
from ttjax.trainers._rally.envs import make_env
from ttjax.trainers._rally.group import Group, learner_parts, speed_used


def build_player_batch(cfg: RallyConfig, players, n_seeds: int, learner: es.ESConfig,
                       file: str | None = None) -> Group | None:
    """One compiled update for players x seeds (lanes player-major), or None if not possible.

    Players differ only in their throw boxes (seed 000 Table 1/9 rows), which become a batched
    input, an env parameter, instead of a constant: one compile and one kernel for every run of a
    sweep (or of `ttjax isr2`'s first sim rounds). Needs table distributions or player-model files
    (`file:<path>`, ttjax.human_models) with equal component counts, an env that takes its throw
    boxes as a parameter (`with_throw_boxes`, envs.rally.RallyEnv) and, with `throw_spin: player`,
    players of one spin distribution (a file that carries a measured spin is never batched).
    """
    named_or_file = all(":" not in p or p.startswith("file:") for p in players)
    if len(players) < 2 or not named_or_file or "ball_distribution" in cfg.env:
        return None
    from ttjax import samplers

    def boxes_of(p):
        return samplers.distribution_from_file(p[5:]) if p.startswith("file:") else samplers.distribution(p)

    def spin_of(p):
        if p.startswith("file:"):
            return None if samplers.player_model_spin(p[5:]) is not None else samplers.player_spin("")
        return samplers.player_spin(p)

    boxes = [boxes_of(p) for p in players]
    if len({b.n_components for b in boxes}) != 1:
        return None
    if cfg.env.get("throw_spin") == "player":
        spins = [spin_of(p) for p in players]
        if None in spins or len(set(spins)) != 1:
            return None                  # their spins differ: not only their boxes
    env = make_env(cfg, players[0], file)
    if not callable(getattr(env, "with_throw_boxes", None)):
        return None
    lanes = [b for b in boxes for _ in range(n_seeds)]
    stacked = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *lanes)
    pol, fp, es_cfg, scale, keys, n_eval = learner_parts(cfg, env, learner)

    env_with = env.with_throw_boxes

    mesh = distributed.mesh_for(es_cfg.n_directions)

    def update(b, state, key):
        return es.make_update(env_with(b), fp, es_cfg, scale, cfg.policy.obs_clip, keys, mesh)(state, key)

    def evaluate(b, theta, norm, key):
        return es.make_evaluate(env_with(b), fp, es_cfg.horizon, scale, n_eval, cfg.policy.obs_clip,
                                es_cfg.obs_norm, keys)(theta, norm, key)

    if mesh is None and cfg.speed.lanes_one_batch:
        lanes_update = jax.jit(es.make_lanes_update(env, fp, es_cfg, scale, cfg.policy.obs_clip, keys,
                                                    env_for=env_with, lane_params=stacked))
    else:
        upd = jax.jit(jax.vmap(update))
        lanes_update = lambda st, k: upd(stacked, st, k)
    ev = jax.jit(jax.vmap(evaluate))
    return Group(env, pol, fp, es_cfg, lanes_update, lambda th, n, k: ev(stacked, th, n, k), n_eval,
                 speed_used(cfg, env, es_cfg, mesh))
