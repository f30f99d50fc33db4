"""ttjax.batching.batched_like: values unchanged, in and out of vmap, for keys and arrays."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import batching


def _episode(key, use):
    x0 = jax.random.normal(key, (3,))
    init = (x0, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32), jnp.zeros((), bool))
    if use:
        init = batching.batched_like(key, init)

    def body(c, _):
        x, total, n, flag = c
        x = 0.9 * x + jnp.sin(x)
        return (x, total + x.sum(), n + 1, flag | (x[0] > 0.5)), x[1]

    return jax.lax.scan(body, init, None, length=7)


def test_batched_like_keeps_values_under_vmap_and_outside():
    keys = jax.random.split(jax.random.PRNGKey(0), 5)
    plain = jax.vmap(lambda k: _episode(k, False))(keys)
    forced = jax.vmap(lambda k: _episode(k, True))(keys)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(forced)):
        assert a.dtype == b.dtype and a.shape == b.shape
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    one = _episode(keys[0], True)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(jax.tree.map(lambda x: x[0], forced))):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # typed keys and plain arrays as the reference; -0.0 and NaN pass through bit for bit
    tree = (jnp.array([-0.0, jnp.nan, 1.5]), jnp.int32(3))
    for ref in (jax.random.key(1), jnp.arange(4.0)):
        out = batching.batched_like(ref, tree)
        assert np.signbit(np.asarray(out[0])[0]) and np.isnan(np.asarray(out[0])[1]) and int(out[1]) == 3
