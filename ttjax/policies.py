"""Policies for ES: the 976-parameter gated dilated 1-D CNN of seed 000 Table 2, a small MLP,
and observation normalization with running (Welford/Chan) statistics.

A policy is a pair of pure functions over a parameter pytree; `flat(policy, key)` turns it into
a flat float32 vector for ES (`jax.flatten_util.ravel_pytree`). Actions are tanh in [-1, 1]
times `action_scale` (the joint velocity limits qd_max in rad/s or m/s, given at apply time).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct
from jax.flatten_util import ravel_pytree

from ttjax import config

# Seed 000 Table 2 (E, "Model Architecture"): kernel size 2 is stated in REFERENCE.md
# ("Learners": kernel 2, valid padding); filters and dilations per layer are Table 2's rows.
CNN_FILTERS = (8, 12, 8)
CNN_DILATIONS = (1, 2, 4)
CNN_KERNEL = 2


@dataclasses.dataclass(frozen=True)
class PolicyConfig:
    """Which policy, and its sizes (the YAML `policy:` section)."""

    kind: str = config.choice("cnn", "cnn", "mlp", doc="cnn: seed 000 Table 2; mlp: small baseline")
    mlp_hidden: tuple[int, ...] = (16,)
    init_scale: float = config.bounded(1.0, lo=0.0, doc="multiplies the LeCun-normal init; 0 = zeros")
    obs_clip: float = config.bounded(5.0, lo=0.0, lo_open=True, doc="normalized obs clipped to +-this")


class Policy(NamedTuple):
    """init(key) -> params pytree; apply(params, obs_normalized (T, C), action_scale (A,)) -> (A,)."""

    init: Callable
    apply: Callable
    obs_shape: tuple[int, int]
    action_size: int


def _lecun(key, shape, fan_in, scale):
    return scale * jax.random.normal(key, shape, jnp.float32) / math.sqrt(fan_in)


def _dilated_conv(layer, x, dilation):
    # Kernel 2, valid padding: out[t] = x[t] W0 + x[t + dilation] W1 + b, so no conv op is needed
    # and a vmap over thousands of perturbed policies becomes plain batched matmuls.
    return x[:-dilation] @ layer["w"][0] + x[dilation:] @ layer["w"][1] + layer["b"]


def cnn(obs_shape=(8, 11), action_size=8, cfg: PolicyConfig = PolicyConfig()) -> Policy:
    """Seed 000 Table 2: three valid 1-D convs, kernel 2, dilations 1, 2, 4, filters 8, 12, 8.

    Layers 1 and 2 are gated, tanh(conv) * sigmoid(conv'), layer 3 a plain tanh conv
    (REFERENCE.md, "Learners"): 2(2*11*8 + 8) + 2(2*8*12 + 12) + (2*12*8 + 8) = 976 parameters.
    On 8 time steps the valid convs leave 7, 5 and 1 steps, so layer 3's 8 filters at the last
    (only) step are the 8 joint-velocity actions.
    """
    steps, channels = obs_shape
    if CNN_FILTERS[-1] != action_size:
        raise ValueError(f"CNN's last layer has {CNN_FILTERS[-1]} filters, env wants {action_size} actions")
    out_steps = steps - sum(d * (CNN_KERNEL - 1) for d in CNN_DILATIONS)
    if out_steps < 1:
        raise ValueError(f"CNN needs >= {steps - out_steps + 1} observation steps, got {steps}")
    gated = (True, True, False)

    def init(key):
        params, c_in = {}, channels
        keys = jax.random.split(key, 2 * len(CNN_FILTERS))
        for i, (c_out, g) in enumerate(zip(CNN_FILTERS, gated)):
            fan_in = CNN_KERNEL * c_in
            layer = {"tanh": {"w": _lecun(keys[2 * i], (CNN_KERNEL, c_in, c_out), fan_in, cfg.init_scale),
                              "b": jnp.zeros((c_out,), jnp.float32)}}
            if g:
                layer["gate"] = {"w": _lecun(keys[2 * i + 1], (CNN_KERNEL, c_in, c_out), fan_in, cfg.init_scale),
                                 "b": jnp.zeros((c_out,), jnp.float32)}
            params[f"conv{i + 1}"] = layer
            c_in = c_out
        return params

    def apply(params, obs, action_scale):
        x = obs
        for i, dil in enumerate(CNN_DILATIONS):
            layer = params[f"conv{i + 1}"]
            h = jnp.tanh(_dilated_conv(layer["tanh"], x, dil))
            if "gate" in layer:
                h = h * jax.nn.sigmoid(_dilated_conv(layer["gate"], x, dil))
            x = h
        return x[-1] * action_scale

    return Policy(init, apply, (steps, channels), action_size)


def mlp(obs_shape=(8, 11), action_size=8, cfg: PolicyConfig = PolicyConfig()) -> Policy:
    """Flattened observation -> tanh hidden layers -> tanh actions (a small baseline)."""
    sizes = (obs_shape[0] * obs_shape[1], *cfg.mlp_hidden, action_size)

    def init(key):
        keys = jax.random.split(key, len(sizes) - 1)
        return {f"dense{i + 1}": {"w": _lecun(k, (a, b), a, cfg.init_scale), "b": jnp.zeros((b,), jnp.float32)}
                for i, (k, a, b) in enumerate(zip(keys, sizes[:-1], sizes[1:]))}

    def apply(params, obs, action_scale):
        x = obs.reshape(-1)
        for i in range(len(sizes) - 1):
            x = jnp.tanh(x @ params[f"dense{i + 1}"]["w"] + params[f"dense{i + 1}"]["b"])
        return x * action_scale

    return Policy(init, apply, tuple(obs_shape), action_size)


def make(cfg: PolicyConfig, obs_shape, action_size) -> Policy:
    return {"cnn": cnn, "mlp": mlp}[cfg.kind](tuple(obs_shape), int(action_size), cfg)


class FlatPolicy(NamedTuple):
    """A policy over a flat parameter vector: what ES perturbs."""

    theta0: jax.Array                 # (d,) initial parameters
    apply: Callable                   # apply(theta (d,), obs_normalized, action_scale) -> (A,)
    unravel: Callable                 # theta -> params pytree (for export and inspection)
    obs_shape: tuple[int, int]
    action_size: int

    @property
    def dim(self) -> int:
        return int(self.theta0.shape[0])


def flat(policy: Policy, key) -> FlatPolicy:
    theta0, unravel = ravel_pytree(policy.init(key))
    return FlatPolicy(theta0, lambda theta, obs, scale: policy.apply(unravel(theta), obs, scale),
                      unravel, policy.obs_shape, policy.action_size)


def n_params(params) -> int:
    return int(sum(x.size for x in jax.tree_util.tree_leaves(params)))


# ------------------------------------------------------------ observation normalization
@struct.dataclass
class ObsNorm:
    """Running per-channel statistics of observations (the T rows of an obs are T samples).

    count: number of observation rows seen; mean, m2: (C,) Welford mean and sum of squared
    deviations. Frozen during an ES update so the + and - rollouts see the same statistics.
    """

    count: jax.Array
    mean: jax.Array
    m2: jax.Array

    @staticmethod
    def create(channels: int) -> "ObsNorm":
        return ObsNorm(jnp.zeros((), jnp.float32), jnp.zeros((channels,), jnp.float32),
                       jnp.zeros((channels,), jnp.float32))

    @property
    def var(self):
        # With no data yet the policy sees raw observations (std 1).
        return jnp.where(self.count > 1, self.m2 / jnp.maximum(self.count - 1, 1), 1.0)

    def normalize(self, obs, clip: float):
        return jnp.clip((obs - self.mean) / jnp.sqrt(self.var + 1e-8), -clip, clip)


class ObsMoments(NamedTuple):
    """Sufficient statistics of a batch, shifted by a reference mean for float32 stability."""

    count: jax.Array   # ()
    sum: jax.Array     # (C,) sum of (x - shift)
    sumsq: jax.Array   # (C,) sum of (x - shift)^2

    @staticmethod
    def zeros(channels: int) -> "ObsMoments":
        z = jnp.zeros((channels,), jnp.float32)
        return ObsMoments(jnp.zeros((), jnp.float32), z, z)

    def add(self, obs, shift, weight):
        """Add the rows of one observation (T, C) with weight 0 or 1 (alive and finite)."""
        dx = jnp.where(weight > 0, obs - shift, 0.0)
        return ObsMoments(self.count + weight * obs.shape[0], self.sum + weight * dx.sum(0),
                          self.sumsq + weight * (dx * dx).sum(0))


def merge_moments(norm: ObsNorm, moments: ObsMoments) -> ObsNorm:
    """Chan et al. parallel update of `norm` by a batch whose moments were shifted by norm.mean."""
    n_b = moments.count
    safe_n = jnp.maximum(n_b, 1.0)
    mean_b_shift = moments.sum / safe_n
    m2_b = jnp.maximum(moments.sumsq - n_b * mean_b_shift ** 2, 0.0)
    n = norm.count + n_b
    delta = mean_b_shift  # batch mean minus the current mean, as the batch was shifted by it
    safe_total = jnp.maximum(n, 1.0)
    mean = norm.mean + delta * n_b / safe_total
    m2 = norm.m2 + m2_b + delta ** 2 * norm.count * n_b / safe_total
    updated = ObsNorm(n, mean, m2)
    return jax.tree_util.tree_map(lambda new, old: jnp.where(n_b > 0, new, old), updated, norm)
