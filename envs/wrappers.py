"""Batch wrappers for envs: auto-reset with a fresh throw and fresh latencies every episode.

MuJoCo Playground's auto-reset re-uses a cached first state (the same throw forever); here every
finished env is re-drawn by `env.reset` with a fresh key, without paying a reset every step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.base import Env, State


class AutoReset:
    """A batch of `env`s (leading axis B) whose finished episodes restart with fresh draws.

    `step` runs `vmap(env.step)`, then resets up to `max_resets` of the envs that finished
    (a fixed number, so shapes stay static and the cost of the throw solve is paid only for
    envs that need it, not for all B every step as a `where(done, reset, state)` would).
    Envs that finished beyond that number stay done (the env is absorbing: no reward) and are
    reset on a later step; `metrics['reset_backlog']` counts them. The returned state of a
    finished env carries its final `reward`, `done = 1` and `metrics`, with `data`, `obs` and
    `info` already those of the new episode (Brax/Playground convention).
    Physics faults end the episode in the env (zero reward, `metrics['physics_fault']`).
    """

    def __init__(self, env: Env, max_resets: int | None = None, reset_fraction: float = 0.0625):
        self.env = env
        self.max_resets = max_resets
        self.reset_fraction = reset_fraction
        self._reset = jax.vmap(env.reset)
        self._step = jax.vmap(env.step)

    def n_resets(self, batch: int) -> int:
        if self.max_resets is not None:
            return max(1, min(batch, int(self.max_resets)))
        return max(1, min(batch, int(round(batch * self.reset_fraction))))

    def reset(self, key: jax.Array, batch: int) -> State:
        state = self._reset(jax.random.split(key, batch))
        state.metrics["reset_backlog"] = jnp.zeros((batch,), jnp.float32)
        return state

    def step(self, state: State, action: jax.Array) -> State:
        # Envs reset on the last step reported done = 1; their new episode starts now.
        live_done = jnp.where(state.info["just_reset"], 0.0, state.done)
        metrics_in = {k: v for k, v in state.metrics.items() if k != "reset_backlog"}
        state = state.replace(done=live_done, metrics=metrics_in,
                              info=dict(state.info, just_reset=jnp.zeros_like(state.info["just_reset"])))
        nxt = self._step(state, action)
        batch = nxt.done.shape[0]
        n = self.n_resets(batch)
        finished = nxt.done > 0
        idx = jnp.nonzero(finished, size=n, fill_value=batch)[0]
        safe = jnp.minimum(idx, batch - 1)
        keys = jax.vmap(lambda k: jax.random.fold_in(k, 0x5EED))(nxt.info["key"][safe])
        fresh = self._reset(keys)
        fresh_info = dict(fresh.info, just_reset=jnp.ones_like(fresh.info["just_reset"]))

        def put(old, new):
            return old.at[idx].set(new, mode="drop")

        data = jax.tree_util.tree_map(put, nxt.data, fresh.data)
        obs = put(nxt.obs, fresh.obs)
        info = jax.tree_util.tree_map(put, nxt.info, fresh_info)
        n_reset = jnp.sum(idx < batch)
        metrics = dict(nxt.metrics)
        metrics["reset_backlog"] = jnp.broadcast_to(
            (jnp.sum(finished) - n_reset).astype(jnp.float32) / batch, (batch,))
        return nxt.replace(data=data, obs=obs, info=info, metrics=metrics)
