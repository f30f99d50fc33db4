"""Rotation helpers: the one home of skew / vee, Rodrigues (axis-angle) and wxyz quaternions.

Every function takes `xp` (`jax.numpy` by default, or `numpy`) where a caller runs it without JAX
(the exporter's chain, the MJCF reader). The formulas are the ones the trained policies and the
sysid fits were made with, operation for operation and in the same order (moved here from
ttjax.robot.model, envs.rally, ttjax.ball.step, ttjax.sysid.effects, ttjax.cell.ball_mjx and
ttjax.robot.limits with identical lowered programs, derivatives included): keep them so, or the
policies' and fits' numbers move. ttjax/export_runtime/safety.py keeps its own numpy
copy of `axis_angle` (the runtime imports nothing from ttjax); tests/test_rotation.py checks it
against this one.
"""

from __future__ import annotations

import jax.numpy as jnp


# ------------------------------------------------------------------ skew / vee
def skew(v, xp=jnp):
    """[v]x (3, 3) of a vector v (3,), so that skew(v) @ u == cross(v, u)."""
    x, y, z = v[0], v[1], v[2]
    zero = 0.0 * x
    return xp.stack([xp.stack([zero, -z, y]), xp.stack([z, zero, -x]), xp.stack([-y, x, zero])])


def _twice_axial(m, xp):
    return xp.stack([m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]])


def vee(m, xp=jnp):
    """omega (3,) of a (numerically) skew matrix [omega]x: its antisymmetric part's axial vector."""
    return _twice_axial(m, xp) / 2


def vee_over_dt(rot0, rot1, dt, xp=jnp):
    """Angular velocity (3,) rad/s (world frame) that turns rot0 into rot1 in dt (small-angle)."""
    return 0.5 * _twice_axial(rot1 @ rot0.T, xp) / dt


# ------------------------------------------------------------------ Rodrigues
def axis_angle(axis, angle, xp=jnp, mm=None):
    """Rodrigues' rotation (3, 3) about unit `axis` (3,) by `angle` (rad, scalar).

    `mm(a, b)`: the 3 x 3 product used for k @ k (default `@`); ttjax.robot.model passes its
    backend-switched one (broadcast multiply-adds on an accelerator). k k is formed after sin k,
    as the chain always did (the order sets how reverse-mode sums round)."""
    k = skew(axis, xp)
    return xp.eye(3) + xp.sin(angle) * k + (1.0 - xp.cos(angle)) * (k @ k if mm is None else mm(k, k))


def rotvec_to_mat(rv, xp=jnp):
    """Rotation matrix (3, 3) of a rotation vector rv (3,) (axis * angle, rad): Rodrigues about
    rv / |rv|, with |rv| regularised (1e-20 under the root) so rv = 0 gives the identity and finite
    derivatives. The sysid fits' sensor tilt (ttjax.sysid.effects) was fitted with exactly these
    operations: [k]x written out with literal zeros (`skew`'s 0 * x and single reads of each
    component give the same values and forward derivatives but other reverse-mode roundings) and
    the k k term scaled before the product, ((1 - cos) [k]x) @ [k]x."""
    theta = xp.sqrt(xp.sum(rv ** 2) + 1e-20)
    k = rv / theta
    kx = xp.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return xp.eye(3) + xp.sin(theta) * kx + (1.0 - xp.cos(theta)) * kx @ kx


def rotate_vector(vec, axis, angle, xp=jnp):
    """`vec` (..., 3) rotated about unit `axis` (3,) by `angle` (Rodrigues, vector form)."""
    c, s = xp.cos(angle), xp.sin(angle)
    return vec * c + xp.cross(axis, vec) * s + axis * (xp.sum(vec * axis, -1, keepdims=True)) * (1 - c)


# ------------------------------------------------------------------ quaternions (w, x, y, z)
def quat_mul(a, b, xp=jnp):
    """Hamilton product a b of quaternions (..., 4)."""
    aw, ax, ay, az = a[..., 0], a[..., 1], a[..., 2], a[..., 3]
    bw, bx, by, bz = b[..., 0], b[..., 1], b[..., 2], b[..., 3]
    return xp.stack([aw * bw - ax * bx - ay * by - az * bz, aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx, aw * bz + ax * by - ay * bx + az * bw], -1)


def quat_to_mat(q, xp=jnp):
    """Rotation matrix (..., 3, 3) of a unit quaternion (..., 4)."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return xp.stack([
        xp.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
        xp.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
        xp.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1)], -2)


def mat_to_quat(m, xp=jnp):
    """Rotation matrix (3, 3) -> unit quaternion (w, x, y, z), w >= 0 (branch-free Shepperd)."""
    t = xp.trace(m)
    cands = xp.stack([
        xp.stack([1 + t, m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]]),
        xp.stack([m[2, 1] - m[1, 2], 1 + m[0, 0] - m[1, 1] - m[2, 2], m[0, 1] + m[1, 0], m[0, 2] + m[2, 0]]),
        xp.stack([m[0, 2] - m[2, 0], m[0, 1] + m[1, 0], 1 - m[0, 0] + m[1, 1] - m[2, 2], m[1, 2] + m[2, 1]]),
        xp.stack([m[1, 0] - m[0, 1], m[0, 2] + m[2, 0], m[1, 2] + m[2, 1], 1 - m[0, 0] - m[1, 1] + m[2, 2]])])
    diag = xp.stack([1 + t, 1 + m[0, 0] - m[1, 1] - m[2, 2], 1 - m[0, 0] + m[1, 1] - m[2, 2],
                     1 - m[0, 0] - m[1, 1] + m[2, 2]])
    q = cands[xp.argmax(diag)]
    q = q / xp.linalg.norm(q)
    return q * xp.where(q[0] < 0, -1.0, 1.0)


def quat_log(q, xp=jnp):
    """Rotation vector (axis * angle, rad) of a unit quaternion (4,) with w >= 0."""
    v = q[1:]
    s = xp.linalg.norm(v)
    ang = 2.0 * xp.arctan2(s, q[0])
    return v * xp.where(s > 1e-12, ang / xp.where(s > 1e-12, s, 1.0), 2.0)


def quat_exp(rv, xp=jnp):
    """Unit quaternion (4,) of a rotation vector rv (3,) (axis * angle, rad); inverse of quat_log."""
    ang = xp.linalg.norm(rv)
    half = 0.5 * ang
    k = xp.where(ang > 1e-12, xp.sin(half) / xp.where(ang > 1e-12, ang, 1.0), 0.5)
    return xp.concatenate([xp.cos(half)[None], rv * k])
