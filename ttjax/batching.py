"""Trace-time help for loops under `jax.vmap`.

`lax.scan` and `lax.while_loop` find which parts of their carry are batched by a fixpoint: they
batch the loop body once per pass until the batched set stops growing (a while loop with a
batched predicate then batches its whole carry and the body once more). A rollout's carry
starts with unbatched scalars (returns, flags, a step counter) that the first pass turns
batched, so the body, an env step and most of a rollout's trace time on the CPU, is batched
one extra time. `batched_like` makes every leaf of the initial carry batched up front, with
values unchanged, so the fixpoint holds after its first pass.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def batched_like(ref, tree):
    """`tree` with the same values, every leaf made to depend on `ref` (select(p, x, x)).

    `ref`: an array (or PRNG key) that is batched wherever the loop is, e.g. the episode's key.
    Under vmap each leaf comes out batched; outside vmap it is a no-op select.
    Measured on the rally env (2-core VM): tracing the BGS update 9.5 -> 5.6 s, the evaluation
    10.3 -> 7.4 s, identical numbers.
    """
    bits = jax.random.key_data(ref) if jnp.issubdtype(ref.dtype, jax.dtypes.prng_key) else ref
    flag = jnp.ravel(bits)[0] == 0
    return jax.tree.map(lambda x: jnp.where(flag, x, x), tree)
