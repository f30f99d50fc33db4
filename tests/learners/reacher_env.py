"""A small pure-JAX task with the rally env's contract, for testing learners without MJX:
8 velocity-commanded joints move a tip (a fixed linear map of q) to a per-episode 3-D target.

Observation (8, 11): the last 8 rows of [target_m (3), q (8)], as the rally env stacks
[ball position, joint positions]. Leaving the joint range is a fault (done, physics_fault = 1);
the sparse reward is +1 the first time the tip comes within `reach_m` of the target.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class State:
    data: dict
    obs: jax.Array
    reward: jax.Array
    done: jax.Array
    metrics: dict
    info: dict


class Reacher:
    observation_size = (8, 11)
    action_size = 8
    action_scale = (1.0,) * 8   # actions are joint velocities in rad/s, at most 1

    def __init__(self, dt_s=0.05, q_limit=1.5, reach_m=0.05, horizon=40):
        self.dt_s, self.q_limit, self.reach_m, self.horizon = dt_s, q_limit, reach_m, horizon
        self.tip_map = jax.random.normal(jax.random.PRNGKey(7), (3, 8)) / jnp.sqrt(8.0)

    def _row(self, target, q):
        return jnp.concatenate([target, q])

    def reset(self, key) -> State:
        kq, kt = jax.random.split(key)
        q = jax.random.uniform(kq, (8,), minval=-0.3, maxval=0.3)
        target = jax.random.uniform(kt, (3,), minval=-0.5, maxval=0.5)
        hist = jnp.tile(self._row(target, q), (8, 1))
        z = jnp.zeros(())
        return State({"q": q, "target": target, "t": z, "reached": z}, hist, z, z,
                     {"physics_fault": z, "sparse_reward": z}, {})

    def step(self, state: State, action) -> State:
        d = state.data
        q = d["q"] + self.dt_s * jnp.clip(action, -1.0, 1.0)
        dist = jnp.linalg.norm(self.tip_map @ q - d["target"])
        fault = jnp.any(jnp.abs(q) > self.q_limit).astype(jnp.float32)
        newly = (dist < self.reach_m) & (d["reached"] == 0)
        t = d["t"] + 1
        done = jnp.maximum(fault, (t >= self.horizon).astype(jnp.float32))
        obs = jnp.concatenate([state.obs[1:], self._row(d["target"], q)[None]], axis=0)
        data = {"q": q, "target": d["target"], "t": t, "reached": jnp.maximum(d["reached"], newly)}
        return State(data, obs, -dist * self.dt_s, done,
                     {"physics_fault": fault, "sparse_reward": newly.astype(jnp.float32)}, {})
