"""The MJCF scene and the robot's forward kinematics: MJX (`paddle_pose`) and a plain-array
chain (`chain_paddle_pose`, same numbers, evaluable by numpy for the exporter).

Everything here is pure and jit/vmap-able in the joint vector q (8,) of `JOINT_NAMES` order.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import rotation
from ttjax.errors import InputError
from ttjax.robot.limits import JOINT_NAMES, SCENE_XML, KinematicChain, read_limits_file


def mjx_module():
    """`mujoco.mjx`, imported with its notices about optional backends ("Failed to import warp")
    sent to stderr: it prints them on stdout, which would break the `--json` output of the CLI
    and the benches."""
    import contextlib
    import sys

    with contextlib.redirect_stdout(sys.stderr):
        from mujoco import mjx
    return mjx


def scene_path():
    """Path of assets/scene.xml (table, net, floor, visual ball, robot)."""
    return SCENE_XML


@functools.lru_cache(maxsize=1)
def _load_cached():
    import mujoco

    if not SCENE_XML.is_file():
        raise InputError("scene MJCF not found", file=str(SCENE_XML))
    try:
        model = mujoco.MjModel.from_xml_path(str(SCENE_XML))
    except ValueError as err:
        raise InputError(f"MJCF does not compile: {str(err).splitlines()[0]}", file=str(SCENE_XML)) from None
    names = tuple(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(model.njnt))
    if names != JOINT_NAMES:
        raise InputError(f"joints must be {list(JOINT_NAMES)}, got {list(names)}", file=str(SCENE_XML))
    return model


def load_mjmodel():
    """The compiled scene as a `mujoco.MjModel` (a fresh copy: callers may edit it)."""
    import copy

    return copy.copy(_load_cached())


def blade_disc() -> tuple[float, float]:
    """(radius_m, half_thickness_m) of the paddle as every consumer models it: the equal-area disc of
    the MJCF's elliptical blade (geom `paddle_blade`, semi-axes a x b: radius sqrt(a b)) and the
    blade's half thickness. The one paddle geometry (docs/CONTRACTS.md): the ball's paddle contact
    (ttjax.ball.paddle_dimensions), the safety layer (RobotLimits.paddle_radius_m) and the cell read it."""
    a, b, half = (float(x) for x in _load_cached().geom("paddle_blade").size)
    return float(np.sqrt(a * b)), half


def load_mjx(mjmodel=None):
    """The scene as an `mjx.Model` (JAX backend, float32)."""
    mjx = mjx_module()

    return mjx.put_model(mjmodel if mjmodel is not None else _load_cached(), impl="jax")


@functools.lru_cache(maxsize=1)
def _site_ids():
    import mujoco

    m = _load_cached()
    return (mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "paddle"),
            mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "flange"))


def _kinematics(mjx_model, q):
    mjx = mjx_module()

    data = mjx.make_data(mjx_model)
    return mjx.kinematics(mjx_model, data.replace(qpos=jnp.asarray(q, data.qpos.dtype)))


def site_poses(mjx_model, q):
    """((paddle pos, rot), (flange pos, rot)) in the world frame from one `mjx.kinematics` call."""
    data = _kinematics(mjx_model, q)
    return tuple((data.site_xpos[i], data.site_xmat[i].reshape(3, 3)) for i in _site_ids())


def paddle_pose(mjx_model, q):
    """Paddle centre position (3,) m and rotation (3, 3) in the world frame, by
    `mjx.kinematics`; columns are the paddle axes, face normal = rot[:, 2].

    On CPU, `chain_paddle_pose` gives the same numbers (tests: < 1e-5) far faster: measured
    (CPU, 2 cores shared, jit+vmap over 64 poses) 1.5 ms vs 0.8 s for mjx.kinematics."""
    return site_poses(mjx_model, q)[0]


def flange_pose(mjx_model, q):
    """Flange (ROS-Industrial `flange` frame = link_6) position and rotation, world frame."""
    return site_poses(mjx_model, q)[1]


def paddle_velocity(mjx_model, q, qd):
    """Paddle centre linear (3,) m/s and angular (3,) rad/s velocity, world frame.

    Exact Jacobian-vector product: forward-mode autodiff of `paddle_pose` along qd (no
    finite differences); omega comes from dR/dt = [omega]x R.
    """
    (pos, rot), (vel, rot_dot) = jax.jvp(lambda x: paddle_pose(mjx_model, x), (q,), (qd,))
    return vel, rotation.vee(rot_dot @ rot.T)


# ---------------------------------------------------------------- plain-array chain
# The chain's 3 x 3 products on an accelerator as broadcast multiply-adds, not `@`: on a GPU a batch
# of tiny dots becomes one small GEMM kernel each (the safety layer alone evaluates the chain six
# times a step), where elementwise arithmetic fuses into the step's other kernels. H100, paper-size
# BGS update (a kernel profile of 2026-12-23, in the git history of experiments/bench/RESULTS.md):
# small GEMM kernels, 45 a step, took ~55 ms of a 15-run update's 295 ms (read as these dots: the
# env step has no other matrix products). On the CPU `@` is faster (2-core VM, 20 steps of 6000
# rally envs: 1.43 s with `@`, 2.40 s broadcast), so it stays there. `KinematicChain.products`
# picks: "auto" is that backend rule, "broadcast" / "matmul" force one on any backend.
CHAIN_PRODUCTS = ("auto", "broadcast", "matmul")


def resolve_products(products: str = "auto") -> str:
    """"broadcast" or "matmul": what `products` (CHAIN_PRODUCTS) means on the default backend."""
    if products not in CHAIN_PRODUCTS:
        raise InputError(f"must be one of {list(CHAIN_PRODUCTS)}, got {products!r}", field="chain_products")
    if products == "auto":
        return "broadcast" if jax.default_backend() != "cpu" else "matmul"
    return products


def _mm(a, b, products: str = "auto"):
    """a @ b for (3, 3) matrices (numpy or jax arrays), by `products` (CHAIN_PRODUCTS)."""
    return (a[:, :, None] * b[None, :, :]).sum(axis=1) if resolve_products(products) == "broadcast" else a @ b


def _mv(a, v, products: str = "auto"):
    """a @ v for a (3, 3) matrix and a (3,) vector, by `products` (CHAIN_PRODUCTS)."""
    return (a * v[None, :]).sum(axis=1) if resolve_products(products) == "broadcast" else a @ v


def chain_joint_frames(chain: KinematicChain, q, xp=jnp):
    """World poses [(pos (3,), rot (3,3))] * 8 of every joint's body frame (after its motion) for joint
    vector q; the last is `chain_frames`'.

    `xp` is `jax.numpy` or `numpy`: the exporter runs the same arithmetic without JAX.
    The 8 joints are unrolled (a fixed, tiny chain), so this traces to a flat graph.
    The 3 x 3 products follow `chain.products`.
    """
    p = chain.products
    mm = lambda a, b: _mm(a, b, p)   # noqa: E731
    pos = xp.zeros(3)
    rot = xp.eye(3)
    frames = []
    for i in range(len(JOINT_NAMES)):
        pos = pos + _mv(rot, chain.joint_pos[i], p)
        rot = mm(rot, chain.joint_rot[i])
        if chain.joint_is_slide[i]:
            pos = pos + _mv(rot, chain.joint_axis[i] * q[i], p)
        else:
            rot = mm(rot, rotation.axis_angle(chain.joint_axis[i], q[i], xp, mm=mm))
        frames.append((pos, rot))
    return frames


def chain_frames(chain: KinematicChain, q, xp=jnp):
    """World pose (pos (3,), rot (3,3)) of the last joint frame (j6) for joint vector q
    (`chain_joint_frames`' last)."""
    return chain_joint_frames(chain, q, xp)[-1]


def chain_paddle_pose(chain: KinematicChain, q, xp=jnp):
    """Paddle centre and rotation by the plain-array chain (agrees with `paddle_pose`)."""
    pos, rot = chain_frames(chain, q, xp)
    return pos + _mv(rot, chain.paddle_pos, chain.products), _mm(rot, chain.paddle_rot, chain.products)


def chain_paddle_velocity(chain: KinematicChain, q, qd):
    """`paddle_velocity` on the plain-array chain (JAX only): cheaper to compile."""
    (_, rot), (vel, rot_dot) = jax.jvp(lambda x: chain_paddle_pose(chain, x), (q,), (qd,))
    return vel, rotation.vee(_mm(rot_dot, rot.T, chain.products))


def chain_flange_pose(chain: KinematicChain, q, xp=jnp):
    pos, rot = chain_frames(chain, q, xp)
    return pos + _mv(rot, chain.flange_pos, chain.products), _mm(rot, chain.flange_rot, chain.products)


def paddle_lowest_z(limits, pos, rot, xp=jnp):
    """Height (m) of the blade's lowest point: a disc of the limits' radius and thickness
    centred at `pos` with normal rot[:, 2]."""
    n_z = rot[2, 2]
    return (pos[2] - limits.paddle_radius_m * xp.sqrt(xp.maximum(1.0 - n_z * n_z, 0.0))
            - limits.paddle_half_thickness_m * xp.abs(n_z))


def home_q():
    """Forehand-ready home pose (8,) from robot_limits.yaml `home_pose` (seed 000 D.1:
    "the robot starts from a forehand-pose as the home position")."""
    home = read_limits_file()["home_pose"]
    try:
        vals = [float(home["gantry_x_m"]), float(home["gantry_y_m"])]
        vals += [float(np.deg2rad(home[f"j{i}_deg"])) for i in range(1, 7)]
    except KeyError as err:
        raise InputError("missing entry", field=f"home_pose.{err.args[0]}") from None
    return jnp.asarray(vals, jnp.float32)
