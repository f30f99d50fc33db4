"""Batch wrappers for envs: auto-reset with a fresh throw and fresh latencies every episode.

MuJoCo Playground's auto-reset re-uses a cached first state (the same throw forever); here every
finished env restarts with a throw never used before and new latency draws, without paying a
throw solve for every env at every step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from envs.base import State


@struct.dataclass
class AutoResetState:
    """A batch of env states plus the pool of solved throws the next episodes will use."""

    env: State            # leading axis B
    pool: object          # samplers.Throw with leading axis P (each used once)
    cursor: jax.Array     # int32: next unused pool entry
    pool_key: jax.Array   # key for the next pool
    refills: jax.Array    # int32: pools drawn so far


class AutoReset:
    """Batched env (leading axis B) whose finished episodes restart with fresh draws.

    Throws come from a pool of P solved throws (one vmapped, fully parallel solve, so an
    accelerator pays the solver's sequential Newton/flight loop once per P throws, not once per
    step); each pool entry is used by one episode only, and a new pool is drawn (a `lax.cond`,
    i.e. only on the steps that need it) before the old one runs out. Latencies and observation
    noise are drawn per episode by `env.reset_with_throw`.

    Per step at most R = `max_resets` finished envs restart (a static number; finished envs
    beyond it stay done, pay nothing - the env is absorbing - and restart on a later step;
    `metrics['reset_backlog']` is their share). A finished env's returned state carries its
    final reward, done = 1 and metrics, with data, obs and info already those of its new
    episode (the Brax/Playground convention). Physics faults end an episode in the env
    (reward zeroed, `metrics['physics_fault']`), so they never reach a learner.
    """

    def __init__(self, env, max_resets: int | None = None, reset_fraction: float = 1 / 16,
                 pool_factor: int = 8):
        self.env = env
        self.max_resets = max_resets
        self.reset_fraction = reset_fraction
        self.pool_factor = pool_factor

    def n_resets(self, batch: int) -> int:
        if self.max_resets is not None:
            return max(1, min(batch, int(self.max_resets)))
        return max(1, min(batch, int(round(batch * self.reset_fraction))))

    def pool_size(self, batch: int) -> int:
        return max(batch, self.pool_factor * self.n_resets(batch))

    def _draw_pool(self, key, batch):
        return jax.vmap(self.env.sample_throw)(jax.random.split(key, self.pool_size(batch)))

    def reset(self, key: jax.Array, batch: int) -> AutoResetState:
        k_env, k_pool, k_next = jax.random.split(key, 3)
        state = jax.vmap(self.env.reset)(jax.random.split(k_env, batch))
        state.metrics["reset_backlog"] = jnp.zeros((batch,), jnp.float32)
        return AutoResetState(env=state, pool=self._draw_pool(k_pool, batch),
                              cursor=jnp.zeros((), jnp.int32), pool_key=k_next,
                              refills=jnp.zeros((), jnp.int32))

    def step(self, ws: AutoResetState, action: jax.Array) -> AutoResetState:
        state = ws.env
        batch = state.done.shape[0]
        n = self.n_resets(batch)
        # Envs reset on the last step reported done = 1; their new episode starts now.
        metrics_in = {k: v for k, v in state.metrics.items() if k != "reset_backlog"}
        state = state.replace(done=jnp.where(state.info["just_reset"], 0.0, state.done), metrics=metrics_in,
                              info=dict(state.info, just_reset=jnp.zeros_like(state.info["just_reset"])))
        nxt = jax.vmap(self.env.step)(state, action)

        # Refill the pool when fewer than n unused throws are left.
        pool_n = self.pool_size(batch)
        need = ws.cursor + n > pool_n
        k_pool, k_after = jax.random.split(ws.pool_key)
        pool, cursor, pool_key = jax.lax.cond(
            need, lambda: (self._draw_pool(k_pool, batch), jnp.zeros((), jnp.int32), k_after),
            lambda: (ws.pool, ws.cursor, ws.pool_key))

        finished = nxt.done > 0
        idx = jnp.nonzero(finished, size=n, fill_value=batch)[0]
        slot = cursor + jnp.arange(n, dtype=jnp.int32)
        throws = jax.tree_util.tree_map(lambda a: a[slot], pool)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 0x5EED))(nxt.info["key"][jnp.minimum(idx, batch - 1)])
        fresh = jax.vmap(self.env.reset_with_throw)(keys, throws)
        fresh_info = dict(fresh.info, just_reset=jnp.ones_like(fresh.info["just_reset"]))

        def put(old, new):
            return old.at[idx].set(new, mode="drop")

        n_reset = jnp.sum(idx < batch).astype(jnp.int32)
        metrics = dict(nxt.metrics)
        metrics["reset_backlog"] = jnp.broadcast_to(
            (jnp.sum(finished) - n_reset).astype(jnp.float32) / batch, (batch,))
        env_state = nxt.replace(data=jax.tree_util.tree_map(put, nxt.data, fresh.data),
                                obs=put(nxt.obs, fresh.obs),
                                info=jax.tree_util.tree_map(put, nxt.info, fresh_info), metrics=metrics)
        return AutoResetState(env=env_state, pool=pool, cursor=cursor + n_reset, pool_key=pool_key,
                              refills=ws.refills + need.astype(jnp.int32))
