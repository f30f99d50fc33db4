"""Inverse kinematics of the paddle: damped least squares on the plain-array chain, a fixed
number of iterations in one `lax.scan`, joint limits enforced every iteration; vmappable.

Used by the stroke env's `robot` mode, scripted controllers and the reach analysis.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from ttjax.robot.model import chain_paddle_pose


@struct.dataclass
class IKResult:
    q: jnp.ndarray               # (8,) joint vector inside the limits
    pos_err_m: jnp.ndarray       # |paddle centre - target|
    normal_err_rad: jnp.ndarray  # angle between face normal and target normal (0 if none given)
    success: jnp.ndarray         # pos_err_m <= pos_tol_m and normal_err_rad <= normal_tol_rad


def _residual(limits, q, target_pos, target_normal, normal_weight):
    pos, rot = chain_paddle_pose(limits.chain, q)
    err = target_pos - pos
    if target_normal is None:
        return err
    return jnp.concatenate([err, normal_weight * (target_normal - rot[:, 2])])


def ik(limits, target_pos, target_normal=None, q_init=None, *, n_iters: int = 80,
       damping: float = 0.03, normal_weight: float = 0.3, max_step: float = 0.3,
       pos_tol_m: float = 0.005, normal_tol_rad: float = 0.05) -> IKResult:
    """q with the paddle centre at target_pos (3,) m (and face normal along target_normal
    (3,), unit, if given), starting from q_init (default: home_q()).

    Each iteration: dq = J^T (J J^T + damping^2 I)^-1 e with e the position error (and
    normal_weight times the normal error), each component of dq clipped to +-max_step
    (m or rad), then q clipped to [q_min, q_max].
    """
    from ttjax.robot.model import home_q

    q0 = home_q() if q_init is None else jnp.asarray(q_init, jnp.float32)
    target_pos = jnp.asarray(target_pos, jnp.float32)
    if target_normal is not None:
        target_normal = jnp.asarray(target_normal, jnp.float32)
        target_normal = target_normal / jnp.linalg.norm(target_normal)
    res = lambda q: _residual(limits, q, target_pos, target_normal, normal_weight)  # noqa: E731

    def iterate(q, _):
        err = res(q)
        jac = -jax.jacfwd(res)(q)  # d(paddle)/dq, since err = target - paddle
        gram = jac @ jac.T + (damping ** 2) * jnp.eye(err.shape[0])
        dq = jac.T @ jnp.linalg.solve(gram, err)
        q = jnp.clip(q + jnp.clip(dq, -max_step, max_step), limits.q_min, limits.q_max)
        return q, None

    q, _ = jax.lax.scan(iterate, q0, None, length=n_iters)
    pos, rot = chain_paddle_pose(limits.chain, q)
    pos_err = jnp.linalg.norm(target_pos - pos)
    if target_normal is None:
        normal_err = jnp.asarray(0.0)
    else:
        normal_err = jnp.arccos(jnp.clip(jnp.dot(rot[:, 2], target_normal), -1.0, 1.0))
    return IKResult(q=q, pos_err_m=pos_err, normal_err_rad=normal_err,
                    success=(pos_err <= pos_tol_m) & (normal_err <= normal_tol_rad))


def ik_multistart(limits, target_pos, target_normal=None, q_inits=None, **kwargs) -> IKResult:
    """`ik` from each row of q_inits (k, 8) (vmapped), keeping the best: a success with the
    smallest position error, else the smallest combined error."""
    if q_inits is None:
        from ttjax.robot.model import home_q
        q_inits = home_q()[None]
    results = jax.vmap(lambda q0: ik(limits, target_pos, target_normal, q0, **kwargs))(q_inits)
    score = results.pos_err_m + 0.05 * results.normal_err_rad + jnp.where(results.success, 0.0, 1e3)
    best = jnp.argmin(score)
    return jax.tree.map(lambda x: x[best], results)
