"""Joint limits and the kinematic chain of the 8-DOF robot.

One home per number: the MJCF (assets/irb120t_gantry.xml, sources in assets/README.md) holds
what MJCF can say (joint ranges, the speed limits as its actuators' ctrlrange, masses, link
offsets, placement, the paddle's geometry); robot_limits.yaml holds the rest (acceleration
limits, the safety layer's table clearance and braking, the home pose, the control timing).
Both are read here; nothing is copied from one into the other.
"""

from __future__ import annotations

import functools
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import yaml
from flax import struct

from ttjax import rotation
from ttjax.errors import InputError

JOINT_NAMES = ("gantry_x", "gantry_y", "j1", "j2", "j3", "j4", "j5", "j6")
N_JOINTS = len(JOINT_NAMES)

_DATA = Path(__file__).resolve().parent.parent / "data"
LIMITS_PATH = _DATA / "robot_limits.yaml"
ASSETS = Path(__file__).resolve().parent.parent.parent / "assets"
ROBOT_XML = ASSETS / "irb120t_gantry.xml"
SCENE_XML = ASSETS / "scene.xml"


@struct.dataclass
class KinematicChain:
    """Serial chain world -> paddle as plain arrays, so numpy can evaluate it too.

    Joint i's frame is its body frame (the MJCF puts every joint at its body origin):
    T_i = T_{i-1} * [joint_rot[i], joint_pos[i]] * motion_i(q_i), where motion is a
    rotation about `joint_axis[i]` (hinge) or a translation along it (slide). Fixed bodies
    between joints are folded into the next offset. `paddle_*` and `flange_*` are the
    site frames in the last joint's frame.

    `products` (static, a speed switch): how the chain's 3 x 3 products are computed,
    ttjax.robot.model.CHAIN_PRODUCTS: "auto" (broadcast multiply-adds off the CPU, `@` on the
    CPU), "broadcast" or "matmul" on any backend; the same numbers to float round-off. The rally
    env sets it from its `speed.chain_products`.
    """
    joint_pos: jnp.ndarray       # (8, 3) m, in the previous joint frame
    joint_rot: jnp.ndarray       # (8, 3, 3)
    joint_axis: jnp.ndarray      # (8, 3) unit, in the joint's own frame
    joint_is_slide: tuple = struct.field(pytree_node=False)  # (8,) bool, static under jit
    paddle_pos: jnp.ndarray      # (3,) m, in the j6 frame
    paddle_rot: jnp.ndarray      # (3, 3)
    flange_pos: jnp.ndarray      # (3,)
    flange_rot: jnp.ndarray      # (3, 3)
    products: str = struct.field(pytree_node=False, default="auto")   # model.CHAIN_PRODUCTS


@struct.dataclass
class RobotLimits:
    """Per-joint limits in `JOINT_NAMES` order (m and rad; m/s and rad/s; m/s^2 and rad/s^2),
    plus what the safety layer needs to keep the paddle off the table."""
    q_min: jnp.ndarray
    q_max: jnp.ndarray
    qd_max: jnp.ndarray
    qdd_max: jnp.ndarray
    chain: KinematicChain
    paddle_radius_m: jnp.ndarray          # blade as the equal-area disc of the ellipse
    paddle_half_thickness_m: jnp.ndarray
    table_clearance_m: jnp.ndarray        # lowest blade point kept this far above z = 0
    table_brake_mps2: jnp.ndarray         # deceleration of the blade's descent toward the table
    table_half_extent_m: jnp.ndarray      # (2,) half width (x), half length (y)


# ---------------------------------------------------------------- the limits file
def _need(entry: dict, key: str, where: str):
    if key not in entry:
        raise InputError(f"missing '{key}'", file=str(LIMITS_PATH), field=where)
    return entry[key]


@functools.lru_cache(maxsize=4)
def read_limits_file(path: str | None = None) -> dict:
    """The limits file parsed, with per joint (in JOINT_NAMES order, SI: m, rad) `q_min`, `q_max`
    (the MJCF's joint ranges), `qd_max` (its intvelocity actuators' ctrlrange) and `qdd_max` (the
    file's `accel_max_mps2` for a slide joint, `accel_max_degps2` for a hinge)."""
    import mujoco

    from ttjax.robot.model import load_mjmodel

    path = Path(path) if path else LIMITS_PATH
    if not path.is_file():
        raise InputError("robot limits file not found", file=str(path))
    raw = yaml.safe_load(path.read_text())
    joints = raw.get("joints") if isinstance(raw, dict) else None
    if not isinstance(joints, list):
        raise InputError("must be a list of joints", file=str(path), field="joints")
    names = tuple(j.get("name") for j in joints)
    if names != JOINT_NAMES:
        raise InputError(f"joints must be {list(JOINT_NAMES)} in this order, got {list(names)}",
                         file=str(path), field="joints")
    mj = load_mjmodel()
    accel = []
    for i, j in enumerate(joints):
        where = f"joints.{j['name']}"
        slide = mj.jnt_type[i] == mujoco.mjtJoint.mjJNT_SLIDE
        key, other = ("accel_max_mps2", "accel_max_degps2") if slide else ("accel_max_degps2", "accel_max_mps2")
        if other in j:
            raise InputError(f"'{other}' on a {'slide' if slide else 'hinge'} joint (the MJCF's): use '{key}'",
                             file=str(path), field=f"{where}.{other}")
        a = float(_need(j, key, where))
        if not a > 0:
            raise InputError(f"must be > 0, got {a}", file=str(path), field=f"{where}.{key}")
        accel.append(a if slide else float(np.deg2rad(a)))
    qd_max = np.zeros(N_JOINTS)
    for k in range(mj.nu):
        jid = int(mj.actuator_trnid[k, 0])
        lo, hi = mj.actuator_ctrlrange[k]
        if not (mj.actuator_ctrllimited[k] and lo == -hi and hi > 0):
            raise InputError("each joint's actuator needs a symmetric ctrlrange (its speed limit)",
                             file=str(ROBOT_XML), field=f"actuator {JOINT_NAMES[jid]}")
        qd_max[jid] = hi
    if not np.all(qd_max > 0) or not np.all(mj.jnt_limited[:N_JOINTS]):
        raise InputError("every joint needs a range and an actuator with a ctrlrange", file=str(ROBOT_XML))
    result = {"q_min": mj.jnt_range[:N_JOINTS, 0].copy(), "q_max": mj.jnt_range[:N_JOINTS, 1].copy(),
              "qd_max": qd_max, "qdd_max": np.asarray(accel)}
    result.update({k: raw[k] for k in raw if k != "joints"})
    return result


# ---------------------------------------------------------------- chain from the MJCF
def chain_from_mjmodel(model) -> KinematicChain:
    """Read the world -> paddle chain out of a compiled `mujoco.MjModel`."""
    import mujoco

    def body_of(kind, name):
        return mujoco.mj_name2id(model, kind, name)

    site_paddle = body_of(mujoco.mjtObj.mjOBJ_SITE, "paddle")
    site_flange = body_of(mujoco.mjtObj.mjOBJ_SITE, "flange")
    jids = [body_of(mujoco.mjtObj.mjOBJ_JOINT, n) for n in JOINT_NAMES]
    if min(jids) < 0 or site_paddle < 0 or site_flange < 0:
        raise InputError("MJCF lacks a joint or the paddle/flange site", file=str(ROBOT_XML))
    pos, rot, axis, slide = [], [], [], []
    prev_body = 0  # world
    for jid in jids:
        if np.any(model.jnt_pos[jid] != 0):
            raise InputError("joints must sit at their body origin", file=str(ROBOT_XML),
                             field=JOINT_NAMES[jids.index(jid)])
        body = model.jnt_bodyid[jid]
        # Fold fixed bodies between the previous joint's body and this one.
        path = []
        b = body
        while b != prev_body:
            path.append(b)
            b = model.body_parentid[b]
            if b == 0 and prev_body != 0:
                raise InputError("joints are not one serial chain", file=str(ROBOT_XML))
        r, p = np.eye(3), np.zeros(3)
        for b in reversed(path):
            p = p + r @ model.body_pos[b]
            r = r @ rotation.quat_to_mat(model.body_quat[b], np)
        pos.append(p)
        rot.append(r)
        axis.append(model.jnt_axis[jid])
        slide.append(model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_SLIDE)
        prev_body = body

    def site_in_last(site):
        b, r, p = model.site_bodyid[site], rotation.quat_to_mat(model.site_quat[site], np), model.site_pos[site].copy()
        while b != prev_body:
            p = model.body_pos[b] + rotation.quat_to_mat(model.body_quat[b], np) @ p
            r = rotation.quat_to_mat(model.body_quat[b], np) @ r
            b = model.body_parentid[b]
        return p, r

    pp, pr = site_in_last(site_paddle)
    fp, fr = site_in_last(site_flange)
    f32 = lambda a: jnp.asarray(np.asarray(a), jnp.float32)  # noqa: E731
    return KinematicChain(joint_pos=f32(pos), joint_rot=f32(rot), joint_axis=f32(axis),
                          joint_is_slide=tuple(bool(x) for x in slide), paddle_pos=f32(pp), paddle_rot=f32(pr),
                          flange_pos=f32(fp), flange_rot=f32(fr))


@functools.lru_cache(maxsize=1)
def default_limits() -> RobotLimits:
    """The limits (`read_limits_file`) and the chain of assets/irb120t_gantry.xml; the safety layer's
    blade is the equal-area disc of the MJCF's elliptical blade, its half thickness the blade's."""
    from ttjax.constants import TABLE_HALF_LENGTH_M, TABLE_HALF_WIDTH_M
    from ttjax.robot.model import blade_disc, load_mjmodel

    lim = read_limits_file()
    paddle = lim["paddle"]
    mj = load_mjmodel()
    blade_radius_m, blade_half_m = blade_disc()
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    return RobotLimits(
        q_min=f32(lim["q_min"]), q_max=f32(lim["q_max"]), qd_max=f32(lim["qd_max"]),
        qdd_max=f32(lim["qdd_max"]), chain=chain_from_mjmodel(mj),
        paddle_radius_m=f32(blade_radius_m),
        paddle_half_thickness_m=f32(blade_half_m),
        table_clearance_m=f32(paddle["table_clearance_m"]),
        table_brake_mps2=f32(paddle["table_brake_mps2"]),
        table_half_extent_m=f32([TABLE_HALF_WIDTH_M, TABLE_HALF_LENGTH_M]))
