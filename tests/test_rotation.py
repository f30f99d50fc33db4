"""ttjax.rotation, the one home of the rotation helpers, and the export runtime's numpy copy of
its Rodrigues formula (ttjax/export_runtime/safety.py imports nothing from ttjax, so it keeps
its own `_axis_angle`: checked here against the module on 10^4 random axes and angles)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import rotation as R
from ttjax.export_runtime import safety as np_safety
from ttjax.robot import model

N = 2000


def _axes(rng, n):
    a = rng.normal(size=(n, 3))
    return a / np.linalg.norm(a, axis=1, keepdims=True)


def _quats(rng, n):
    q = rng.normal(size=(n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q * np.where(q[:, :1] < 0, -1.0, 1.0)       # w >= 0, the module's canonical sign


@pytest.fixture(scope="module")
def rng():
    return np.random.default_rng(38)


def test_export_runtime_axis_angle_equals_the_rotation_module(rng):
    n = 10_000
    axes, angles = _axes(rng, n), rng.uniform(-2 * np.pi, 2 * np.pi, n)
    axes[:6] = np.vstack([np.eye(3), -np.eye(3)])       # joint axes of the chain are unit x / y / z
    angles[:3] = 0.0
    # numpy float64, as the runtime: the same numbers (its literal zeros vs the module's 0 * x
    # differ at most in the sign of a zero, which array_equal does not see)
    exported = np.stack([np_safety._axis_angle(a, np.asarray(t)) for a, t in zip(axes, angles)])
    ours = np.stack([R.axis_angle(a, t, np) for a, t in zip(axes, angles)])
    np.testing.assert_array_equal(exported, ours)
    # ... the runtime's batched-angle form against the module per angle
    np.testing.assert_array_equal(np_safety._axis_angle(axes[7], angles[:50]),
                                  np.stack([R.axis_angle(axes[7], t, np) for t in angles[:50]]))
    # jax float32 (the trained policy's chain, with its backend's 3 x 3 product) to float32 rounding
    for mm in (None, model._mm):
        got = jax.vmap(lambda a, t, mm=mm: R.axis_angle(a, t, mm=mm))(jnp.asarray(axes, jnp.float32),
                                                                      jnp.asarray(angles, jnp.float32))
        np.testing.assert_allclose(np.asarray(got), exported, rtol=0, atol=5e-6)


def test_vee_inverts_skew_and_skew_is_the_cross_product(rng):
    v, u = rng.normal(size=(N, 3)), rng.normal(size=(N, 3))
    k = jax.vmap(R.skew)(jnp.asarray(v))
    np.testing.assert_array_equal(np.asarray(jax.vmap(R.vee)(k)), np.asarray(v, np.float32))
    np.testing.assert_allclose(np.asarray(k @ jnp.asarray(u)[..., None])[..., 0], np.cross(v, u), atol=1e-5)
    np.testing.assert_array_equal(R.vee(R.skew(v[0], np), np), v[0])         # numpy in, numpy (float64) out
    assert R.vee(R.skew(v[0], np), np).dtype == np.float64
    # vee of a general matrix: the axial vector of its antisymmetric part
    m = rng.normal(size=(3, 3))
    np.testing.assert_allclose(R.vee(m, np), R.vee((m - m.T) / 2, np), atol=1e-15)


def test_rodrigues_is_orthonormal_and_equals_the_quaternion_exponential(rng):
    axes, angles = _axes(rng, N), rng.uniform(-np.pi, np.pi, N)
    a32, t32 = jnp.asarray(axes, jnp.float32), jnp.asarray(angles, jnp.float32)
    rot = np.asarray(jax.vmap(R.axis_angle)(a32, t32))
    eye = np.broadcast_to(np.eye(3), rot.shape)
    np.testing.assert_allclose(rot @ np.swapaxes(rot, -1, -2), eye, atol=2e-6)
    np.testing.assert_allclose(np.linalg.det(rot), 1.0, atol=2e-6)
    via_quat = np.asarray(jax.vmap(lambda rv: R.quat_to_mat(R.quat_exp(rv)))(a32 * t32[:, None]))
    np.testing.assert_allclose(rot, via_quat, atol=2e-6)
    # the rotation-vector form (sysid sensor tilt) and the vector form (ball step) are the same rotation
    np.testing.assert_allclose(np.asarray(jax.vmap(R.rotvec_to_mat)(a32 * t32[:, None])), rot, atol=2e-6)
    np.testing.assert_array_equal(np.asarray(R.rotvec_to_mat(jnp.zeros(3))), np.eye(3))
    u = rng.normal(size=(N, 3))
    np.testing.assert_allclose(np.asarray(jax.vmap(R.rotate_vector)(jnp.asarray(u, jnp.float32), a32, t32)),
                               (rot @ u[..., None])[..., 0], atol=1e-5)
    # the same with numpy (float64), with either product
    for i in range(20):
        r64 = R.axis_angle(axes[i], angles[i], np)
        np.testing.assert_allclose(r64 @ r64.T, np.eye(3), atol=1e-14)
        np.testing.assert_allclose(r64, R.quat_to_mat(R.quat_exp(axes[i] * angles[i], np), np), atol=1e-14)
        np.testing.assert_allclose(R.axis_angle(axes[i], angles[i], np, mm=np.matmul), r64, atol=0)
        np.testing.assert_allclose(R.rotate_vector(u[i], axes[i], angles[i], np), r64 @ u[i], atol=1e-14)


def test_quaternion_round_trips(rng):
    q = _quats(rng, N)
    q[:4] = [[1.0, 0, 0, 0], [0.0, 1, 0, 0], [0.0, 0, 1, 0], [0.0, 0, 0, 1]]   # each Shepperd branch
    q32 = jnp.asarray(q, jnp.float32)
    mats = jax.vmap(R.quat_to_mat)(q32)
    np.testing.assert_allclose(np.asarray(mats), R.quat_to_mat(q, np), atol=1e-6)   # batched, numpy too
    back = np.asarray(jax.vmap(R.mat_to_quat)(mats))
    # w >= 0 fixes the sign except at w == 0 (a half turn), where q and -q are both canonical
    sign = np.where(np.sum(back * q, -1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(back * sign, q, atol=2e-6)
    assert np.all(back[:, 0] >= 0)
    np.testing.assert_allclose(np.asarray(jax.vmap(R.quat_to_mat)(jnp.asarray(back))), np.asarray(mats), atol=2e-6)
    # the product is the composition of rotations, and q* q the identity
    p32 = jnp.asarray(_quats(rng, N), jnp.float32)
    np.testing.assert_allclose(np.asarray(R.quat_to_mat(R.quat_mul(q32, p32))),
                               np.asarray(R.quat_to_mat(q32) @ R.quat_to_mat(p32)), atol=2e-6)
    ident = R.quat_mul(q32 * jnp.asarray([1.0, -1.0, -1.0, -1.0]), q32)
    np.testing.assert_allclose(np.asarray(ident), np.tile([1.0, 0, 0, 0], (N, 1)), atol=1e-6)
    np.testing.assert_array_equal(R.mat_to_quat(np.eye(3), np), [1.0, 0, 0, 0])


def test_quaternion_exp_and_log_are_inverse(rng):
    rv = _axes(rng, N) * rng.uniform(0, np.pi - 1e-3, (N, 1))
    rv[0] = 0.0
    rv32 = jnp.asarray(rv, jnp.float32)
    q = jax.vmap(R.quat_exp)(rv32)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(q), axis=-1), 1.0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.vmap(R.quat_log)(q)), rv, atol=5e-6)
    qs = jnp.asarray(_quats(rng, N), jnp.float32)
    np.testing.assert_allclose(np.asarray(jax.vmap(R.quat_exp)(jax.vmap(R.quat_log)(qs))), np.asarray(qs), atol=2e-6)
    np.testing.assert_array_equal(np.asarray(R.quat_exp(jnp.zeros(3))), [1.0, 0, 0, 0])
    np.testing.assert_array_equal(np.asarray(R.quat_log(jnp.asarray([1.0, 0, 0, 0]))), np.zeros(3))
    np.testing.assert_allclose(R.quat_log(R.quat_exp(rv[5], np), np), rv[5], atol=1e-13)   # numpy


def test_vee_over_dt_recovers_a_small_constant_rate(rng):
    w, dt = rng.normal(size=(N, 3)) * 5.0, 1e-3
    rot0 = jax.vmap(R.quat_to_mat)(jnp.asarray(_quats(rng, N), jnp.float32))
    step = jax.vmap(R.rotvec_to_mat)(jnp.asarray(w * dt, jnp.float32))       # world-frame turn
    got = jax.vmap(lambda a, b: R.vee_over_dt(a, b, dt))(rot0, step @ rot0)
    np.testing.assert_allclose(np.asarray(got), w, atol=2e-2)              # small-angle, float32
    from envs.rally import vee_over_dt
    assert vee_over_dt is R.vee_over_dt
