"""The rally trainer's env: imported by `env_class`, built from `env:`, its sizes and action scale."""

from __future__ import annotations

import dataclasses
import importlib
import inspect

import jax
import jax.numpy as jnp

from ttjax import config
from ttjax.errors import InputError
from ttjax.trainers._rally.configs import RallyConfig


def import_env_class(spec: str, file: str | None):
    if ":" not in spec:
        raise InputError(f"'{spec}' is not module:Class", file=file, field="env_class")
    mod_name, cls_name = spec.split(":", 1)
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as err:
        raise InputError(f"cannot import env module {mod_name!r} ({err})", file=file, field="env_class") from None
    if not hasattr(mod, cls_name):
        raise InputError(f"module {mod_name!r} has no {cls_name!r}", file=file, field="env_class")
    return mod, getattr(mod, cls_name)


def make_env(cfg: RallyConfig, player: str, file: str | None = None):
    """The env of `player`.

    An env class taking `config` (a dataclass, e.g. envs.rally.RallyConfig) gets it built from
    the `env:` mapping with ttjax.config (errors name `env.<field>`); `player` fills its
    `ball_distribution` unless `env:` sets one. Other classes get `env:` as keywords (plus
    `player` if they take it).
    """
    _, cls = import_env_class(cfg.env_class, file)
    env_dict = dict(cfg.env)
    params = inspect.signature(cls).parameters
    cfg_param = params.get("config")
    if cfg_param is not None and dataclasses.is_dataclass(cfg_param.default):
        cfg_cls = type(cfg_param.default)
        names = {f.name for f in dataclasses.fields(cfg_cls)}
        if "ball_distribution" in names and "ball_distribution" not in env_dict:
            env_dict["ball_distribution"] = player
        env_cfg = config.from_dict(cfg_cls, config._Mapping(env_dict, getattr(cfg.env, "lines", {})),
                                   file=file, prefix="env.")
        return cls(env_cfg)
    if "player" in params:
        env_dict["player"] = player
    takes_any = any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params.values())
    unknown = [k for k in env_dict if k not in params and not takes_any]
    if unknown:
        raise InputError(f"unknown key (known: {', '.join(params)})", file=file, field=f"env.{unknown[0]}")
    return cls(**env_dict)


def action_scale(env) -> jax.Array:
    """Joint velocity limits qd_max (rad/s, m/s): the env's own `action_scale`, else the robot's."""
    scale = getattr(env, "action_scale", None)
    if scale is None:
        from ttjax.robot import default_limits

        scale = default_limits().qd_max
    return jnp.asarray(scale, jnp.float32)


def policy_spaces(cfg: RallyConfig, file: str | None = None) -> tuple[tuple[int, ...], int]:
    """(observation shape, action size) of `cfg`'s env: its class's `spaces()` where it has one
    (envs.rally.RallyEnv and the envs that share its sizes: fixed by the task), else those of a built env."""
    _, cls = import_env_class(cfg.env_class, file)
    spaces = getattr(cls, "spaces", None)
    if callable(spaces):
        obs, act = spaces()
    else:
        env = make_env(cfg, cfg.player, file)
        obs, act = env.observation_size, env.action_size
    return tuple(int(x) for x in obs), int(act)
