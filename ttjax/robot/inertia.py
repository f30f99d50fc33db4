"""The chain's joint-space inertia M(q) in pure JAX, from the MJCF (assets/irb120t_gantry.xml): what the coupled
servo model (ttjax.robot.servo.coupled_servo_step) steps through, per env and step, without MuJoCo.

Each joint's segment is the rigid group of bodies it moves before the next joint (fixed bodies folded in,
the paddle in j6's), one composite body per joint: mass, centre of mass and rotational inertia about it, in
the joint's body frame (ttjax.robot.model.chain_joint_frames). Then

    M(q) = sum_i m_i Jv_i(q)^T Jv_i(q) + Jw_i(q)^T R_i I_i R_i^T Jw_i(q) + diag(armature),

Jv_i, Jw_i the linear and angular velocity Jacobians of segment i's centre of mass (forward mode through the
chain), the same matrix as MuJoCo's mj_fullM (armature included; tests/robot/test_coupled_servo.py checks).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ttjax import rotation
from ttjax.robot.limits import JOINT_NAMES, KinematicChain


@struct.dataclass
class ChainInertia:
    """Per joint's segment (8, JOINT_NAMES order): mass_kg (8,), com_m (8, 3) and inertia_kgm2 (8, 3, 3) about
    that centre, both in the joint's body frame; armature (8,) (kg m^2 or kg, MuJoCo's dof_armature). float32."""
    mass_kg: jnp.ndarray
    com_m: jnp.ndarray
    inertia_kgm2: jnp.ndarray
    armature: jnp.ndarray
    principal_kgm2: jnp.ndarray     # (8, 3) inertia_kgm2's eigenvalues
    principal_axes: jnp.ndarray     # (8, 3, 3) its eigenvectors (columns), in the joint's body frame


def chain_inertia_from_mjmodel(model) -> ChainInertia:
    """The 8 composite segments of a compiled `mujoco.MjModel` (bodies with no joint above them are the
    world's and move nothing)."""
    import mujoco

    jids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
    seg_body = {int(model.jnt_bodyid[j]): i for i, j in enumerate(jids)}
    mass, first, second = np.zeros(8), np.zeros((8, 3)), np.zeros((8, 3, 3))
    for b in range(1, model.nbody):
        # Pose of body b in its segment's frame: compose up to the first jointed ancestor-or-self.
        r, p, a = np.eye(3), np.zeros(3), b
        while a not in seg_body and a != 0:
            p = model.body_pos[a] + rotation.quat_to_mat(model.body_quat[a], np) @ p
            r = rotation.quat_to_mat(model.body_quat[a], np) @ r
            a = int(model.body_parentid[a])
        if a == 0 or model.body_mass[b] <= 0:
            continue
        i = seg_body[a]
        com = p + r @ model.body_ipos[b]
        ri = r @ rotation.quat_to_mat(model.body_iquat[b], np)
        m = float(model.body_mass[b])
        # Accumulate mass, first moment and the inertia about the segment frame's origin (parallel axis).
        mass[i] += m
        first[i] += m * com
        second[i] += ri @ np.diag(model.body_inertia[b]) @ ri.T + m * (com @ com * np.eye(3) - np.outer(com, com))
    com = first / np.maximum(mass, 1e-12)[:, None]
    about_com = second - mass[:, None, None] * (np.einsum("ik,ik->i", com, com)[:, None, None] * np.eye(3)
                                                 - np.einsum("ia,ib->iab", com, com))
    dof = [int(model.jnt_dofadr[j]) for j in jids]
    f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731  numpy: safe to cache and to build under a trace
    eig, axes = np.linalg.eigh(about_com)
    return ChainInertia(mass_kg=f32(mass), com_m=f32(com), inertia_kgm2=f32(about_com),
                        armature=f32(model.dof_armature[dof]), principal_kgm2=f32(np.maximum(eig, 0.0)),
                        principal_axes=f32(axes))


@functools.lru_cache(maxsize=1)
def default_chain_inertia() -> ChainInertia:
    """chain_inertia_from_mjmodel of assets/irb120t_gantry.xml."""
    from ttjax.robot.model import load_mjmodel

    return chain_inertia_from_mjmodel(load_mjmodel())


def mass_matrix(chain: KinematicChain, inertia: ChainInertia, q) -> jnp.ndarray:
    """M(q) (8, 8) (kg, kg m, kg m^2) at joint position q (8,), from the geometric Jacobians: joint k (world axis
    a_k through its frame's origin p_k) moves segment i >= k's centre c_i by a_k x (c_i - p_k) (hinge) or a_k (slide)
    and turns it by a_k (hinge); M = sum_i J_i^T J_i with J_i's rows sqrt(m_i) Jv_i and sqrt(d_ia) (g_ia . Jw_i)
    (d, g: segment i's principal moments and world principal axes). Elementwise products throughout (on a CPU,
    batched 3 x 3 matmuls and reductions of 3 x 3 blocks under vmap cost 10-50x more)."""
    from ttjax.robot.model import chain_joint_frames

    frames = chain_joint_frames(chain.replace(products="broadcast"), q)
    rot = jnp.stack([r for _, r in frames])                                      # (8, 3, 3)
    org = jnp.stack([p for p, _ in frames])                                      # (8, 3)
    axis = jnp.sum(rot * jnp.asarray(chain.joint_axis)[:, None, :], axis=2)      # (8, 3) world axes a_k
    com = org + jnp.sum(rot * jnp.asarray(inertia.com_m)[:, None, :], axis=2)    # (8, 3) centres c_i
    slide = np.asarray(chain.joint_is_slide, bool)
    below = np.tril(np.ones((8, 8), bool))                                       # [i, k]: k <= i moves segment i
    lever = com[:, None, :] - org[None, :, :]                                    # (i, k, 3)
    a = jnp.broadcast_to(axis[None], lever.shape)
    jv = jnp.where(slide[None, :, None], a, jnp.cross(a, lever)) * below[:, :, None]
    jw = a * (below & ~slide[None, :])[:, :, None]
    # World principal axes g_i = R_i Q_i, the angular Jacobian in them: w[i, k, c] = g_i[:, c] . jw[i, k].
    g = jnp.sum(rot[:, :, :, None] * jnp.asarray(inertia.principal_axes)[:, None, :, :], axis=2)      # (8, 3, 3)
    w = jnp.sum(g[:, None, :, :] * jw[:, :, :, None], axis=2)                                         # (i, k, 3)
    rows = jnp.concatenate([jnp.sqrt(jnp.asarray(inertia.mass_kg))[:, None, None] * jv,
                            jnp.sqrt(jnp.asarray(inertia.principal_kgm2))[:, None, :] * w], axis=2)   # (i, k, 6)
    m = jnp.sum(rows[:, :, None, :] * rows[:, None, :, :], axis=(0, 3))
    return m + jnp.diag(jnp.asarray(inertia.armature))


def spd_inverse(m) -> jnp.ndarray:
    """The inverse of a symmetric positive definite (n, n) matrix by Gauss-Jordan without pivoting, unrolled
    (elementwise: it fuses, where a batched LAPACK inverse is a call per matrix)."""
    n = m.shape[-1]
    a = jnp.concatenate([m, jnp.eye(n, dtype=m.dtype)], axis=-1)
    for k in range(n):
        row = a[k] / a[k, k]
        a = a - a[:, k:k + 1] * row[None, :]
        a = a.at[k].set(row)
    return a[:, n:]
