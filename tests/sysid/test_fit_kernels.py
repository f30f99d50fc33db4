"""The fitter's kernels (ttjax.sysid.fit): the Jacobian kernel and the normal-equations kernel give
the normal equations of the whole Jacobian; the uncertainties reuse the linearisations taken at the
optimum and equal those computed afresh."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.sysid import fit as F


def _residual(shared, local, data):
    # y = sum_j local_j t^j / j! + shared_0 t^4 + shared_1 sin(local_0 t), one 3-vector per point
    t = data["t"]
    powers = jnp.stack([t ** j for j in range(local.shape[0])], -1)
    y = powers @ local + shared[0] * t ** 4 + shared[1] * jnp.sin(local[0] * t)
    return y[:, None] * jnp.array([1.0, 0.5, -0.25]) - data["y"]


def _problem(n=11, length=40, p=9, seed=0):
    rng = np.random.default_rng(seed)
    t = np.tile(np.linspace(0.0, 1.0, length), (n, 1)).astype(np.float32)
    true = rng.normal(size=(n, p)).astype(np.float32) * 0.3
    f = F.Fitter(_residual, 2, p)
    y = np.asarray(jax.vmap(_residual, in_axes=(None, 0, 0))(jnp.array([0.7, -0.4]), true,
                                                             {"t": t, "y": np.zeros((n, length, 3), np.float32)}))
    data = {"t": t, "y": (y + 1e-3 * rng.normal(size=y.shape)).astype(np.float32)}
    return f, data, true


def test_the_linearisation_gives_the_normal_equations_of_the_jacobian():
    f, data, true = _problem()
    n, p = true.shape
    q = f.q
    free = np.ones((n, q + p), bool)                    # 11 free parameters: 12 tangents, one zero
    basis = f._basis(free)
    assert basis.shape[1] == 2 * F.TANGENT_BLOCK
    shared = np.tile(np.array([0.5, -0.3], np.float32), (n, 1))
    local = true + 0.05
    w = np.ones(data["t"].shape, np.float32)
    hess, grad, _ = f._linearize(shared, local, data, w, basis, np.float32(1.0))

    def flat(z, d):
        return _residual(z[:q], z[q:], d).reshape(-1)
    for i in range(n):
        z = np.concatenate([shared[i], local[i]])
        d = {k: v[i] for k, v in data.items()}
        jac = np.asarray(jax.jacfwd(flat)(z, d), np.float64)
        r = np.asarray(flat(z, d), np.float64)
        np.testing.assert_allclose(hess[i], jac.T @ jac, rtol=2e-4, atol=1e-5)
        np.testing.assert_allclose(grad[i], jac.T @ r, rtol=2e-4, atol=1e-5)


def test_the_uncertainties_reuse_the_linearisations_at_the_optimum_bit_for_bit():
    f, data, true = _problem(n=9, seed=2)
    n, p = true.shape
    calls = []
    linearize_rows = f._linearize_rows

    def counted(b, sh, loc, rows_sel=None):
        calls.append(b.rows if rows_sel is None else int(np.sum(rows_sel)))
        return linearize_rows(b, sh, loc, rows_sel)
    f._linearize_rows = counted
    # Each row on its own (theta held): a row ends where its Gauss-Newton step no longer pays, at the
    # point it was last linearised at.
    args = (np.array([0.7, -0.4], np.float32), true + 0.1, data, np.zeros(2, bool), np.ones(p, bool), np.zeros(n),
            np.ones(data["t"].shape), 1e-3)
    res = f.fit(*args, max_iterations=25)
    b, _, _, _ = f._batch(*args, None, None, (None,) * 4, 1e-4)
    assert calls[-1] < n                                 # the last linearisation: rows not taken at the optimum
    empty = F._LinCache.empty(n, f.q, p)
    cov, sd = f._uncertainties(b, res.shared, res.local, res.cost, np.ones(data["t"].shape), empty)
    assert np.array_equal(cov, res.shared_cov) and np.array_equal(sd, res.local_sd)
