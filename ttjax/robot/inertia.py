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
    return ChainInertia(mass_kg=f32(mass), com_m=f32(com), inertia_kgm2=f32(about_com),
                        armature=f32(model.dof_armature[dof]))


@functools.lru_cache(maxsize=1)
def default_chain_inertia() -> ChainInertia:
    """chain_inertia_from_mjmodel of assets/irb120t_gantry.xml."""
    from ttjax.robot.model import load_mjmodel

    return chain_inertia_from_mjmodel(load_mjmodel())


def mass_matrix(chain: KinematicChain, inertia: ChainInertia, q) -> jnp.ndarray:
    """M(q) (8, 8) (kg, kg m, kg m^2) at joint position q (8,): one forward-mode pass through the chain per joint."""
    from ttjax.robot.model import chain_joint_frames

    def centres(x):
        frames = chain_joint_frames(chain, x)
        rot = jnp.stack([r for _, r in frames])
        pos = jnp.stack([p for p, _ in frames]) + jnp.einsum("iab,ib->ia", rot, inertia.com_m)
        return pos, rot

    basis = jnp.eye(len(JOINT_NAMES), dtype=jnp.float32)
    (_, rot), (dpos, drot) = jax.vmap(lambda t: jax.jvp(centres, (q,), (t,)), out_axes=((None, None), (0, 0)))(basis)
    w = jnp.einsum("kiab,icb->kiac", drot, rot)                 # dR R^T = [omega]x, (8 tangents, 8 segments, 3, 3)
    omega = 0.5 * jnp.stack([w[..., 2, 1] - w[..., 1, 2], w[..., 0, 2] - w[..., 2, 0], w[..., 1, 0] - w[..., 0, 1]], -1)
    i_world = jnp.einsum("iab,ibc,idc->iad", rot, inertia.inertia_kgm2, rot)
    m = (jnp.einsum("kia,lia,i->kl", dpos, dpos, inertia.mass_kg)
         + jnp.einsum("kia,iab,lib->kl", omega, i_world, omega))
    return 0.5 * (m + m.T) + jnp.diag(inertia.armature)
