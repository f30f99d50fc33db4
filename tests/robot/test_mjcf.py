"""The MJCF (the one home of the robot's ranges, speed limits, masses, offsets and paddle: assets/
README.md) agrees with REFERENCE.md, is what ttjax.robot.limits reads, loads in MuJoCo and MJX, has
no contact pairs, and its forward kinematics puts the flange where the link offsets say."""

import re
from pathlib import Path

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from mujoco import mjx

from ttjax import robot, rotation
from ttjax.robot.limits import read_limits_file

REFERENCE_MD = Path(__file__).resolve().parents[2] / "docs" / "REFERENCE.md"


@pytest.fixture(scope="module")
def mj():
    return robot.load_mjmodel()


@pytest.fixture(scope="module")
def limits_file():
    return read_limits_file()


HOME_QD = jnp.asarray([0.5, -0.3, 1.0, -0.8, 0.6, 2.0, -1.5, 3.0])
GANTRY_SHIFT_M = (0.4, -0.2)


@pytest.fixture(scope="module")
def mjx_kin():
    """Every MJX kinematics result the tests need, from ONE compiled function (MJX compiles
    slowly on CPU): flange at the zero pose and with the gantry moved, paddle poses at
    random q (both sites of all ten poses from one vmapped kinematics), paddle velocity at home."""
    lim = robot.default_limits()
    mx = robot.load_mjx()
    qs = jax.random.uniform(jax.random.PRNGKey(3), (8, 8), minval=lim.q_min, maxval=lim.q_max)
    q_flange = jnp.stack([jnp.zeros(8), jnp.zeros(8).at[0].set(GANTRY_SHIFT_M[0]).at[1].set(GANTRY_SHIFT_M[1])])

    @jax.jit
    def run(qs, q_flange, q_home, qd):
        paddle, flange = jax.vmap(lambda q: robot.site_poses(mx, q))(jnp.concatenate([q_flange, qs]))
        return (jax.tree.map(lambda x: x[:2], flange), jax.tree.map(lambda x: x[2:], paddle),
                robot.paddle_velocity(mx, q_home, qd))

    flange, paddle, velocity = run(qs, q_flange, robot.home_q(), HOME_QD)
    return {"qs": qs, "flange": flange, "paddle": paddle, "velocity": velocity}


def test_loads_in_mujoco_and_mjx(mj):
    assert (mj.nq, mj.nv, mj.nu, mj.na) == (8, 8, 8, 8)
    mx = robot.load_mjx()
    data = mjx.make_data(mx)
    assert data.qpos.shape == (8,)
    # No contact pairs for the JAX backend to evaluate (the ball is analytic).
    assert np.all(mj.geom_contype == 0) and np.all(mj.geom_conaffinity == 0)
    d = mujoco.MjData(mj)
    d.qpos[:] = 0.5
    mujoco.mj_forward(mj, d)
    assert d.ncon == 0


def test_joint_names_ranges_and_speeds_are_the_limits(mj, limits_file):
    names = [mujoco.mj_id2name(mj, mujoco.mjtObj.mjOBJ_JOINT, i) for i in range(mj.njnt)]
    assert tuple(names) == robot.JOINT_NAMES
    assert np.all(mj.jnt_limited)
    assert [mj.jnt_type[i] for i in range(2)] == [mujoco.mjtJoint.mjJNT_SLIDE] * 2
    assert all(mj.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in range(2, 8))
    # Actuators: velocity command range = speed limit (symmetric); integrated target range = joint range.
    np.testing.assert_array_equal(mj.actuator_trnid[:, 0], np.arange(8))
    np.testing.assert_array_equal(mj.actuator_ctrlrange[:, 0], -mj.actuator_ctrlrange[:, 1])
    np.testing.assert_allclose(mj.actuator_actrange, mj.jnt_range)
    # What the limits module reads is the MJCF's, and the safety layer's blade is its blade.
    np.testing.assert_array_equal(limits_file["q_min"], mj.jnt_range[:, 0])
    np.testing.assert_array_equal(limits_file["q_max"], mj.jnt_range[:, 1])
    np.testing.assert_array_equal(limits_file["qd_max"], mj.actuator_ctrlrange[:, 1])
    lim = robot.default_limits()
    np.testing.assert_array_equal(lim.q_min, np.float32(mj.jnt_range[:, 0]))
    np.testing.assert_array_equal(lim.qd_max, np.float32(mj.actuator_ctrlrange[:, 1]))
    a, b, h = mj.geom("paddle_blade").size
    assert float(lim.paddle_radius_m) == pytest.approx(np.sqrt(a * b), rel=1e-7)
    assert float(lim.paddle_half_thickness_m) == pytest.approx(h, rel=1e-7)
    # One paddle geometry: the ball collides with the same disc, and no data file holds a blade size.
    from ttjax import ball
    from ttjax.ball.params import _presets

    assert ball.paddle_dimensions() == pytest.approx((np.sqrt(a * b), h), rel=1e-7)
    assert "paddle" not in _presets()


def _reference():
    if not REFERENCE_MD.is_file():
        pytest.skip(f"{REFERENCE_MD} not present")
    return REFERENCE_MD.read_text()


def _reference_offsets():
    """The IRB 120 link offsets of REFERENCE.md "Robot" (xacro <origin>), joint -> (3,) m."""
    text = _reference()
    block = re.search(r"IRB 120 link offsets.*?:\n(.*?)\n- ", text, re.S).group(1)
    off = {"j1": np.zeros(3)}
    for m in re.finditer(r"j(\d) \+([\d.]+) ([xyz])", block):
        off[f"j{m.group(1)}"] = float(m.group(2)) * np.eye(3)["xyz".index(m.group(3))]
    assert sorted(off) == [f"j{i}" for i in range(1, 7)]
    return off


def test_ranges_speeds_masses_offsets_match_reference_md(mj):
    text = _reference()
    ranges = re.search(r"Joint ranges \(deg\): (.*?)\.\n", text, re.S).group(1)
    lo, hi = [], []
    for m in re.finditer(r"j(\d) (?:\+-(\d+)|(-?\d+)\.\.\+?(-?\d+))", ranges):
        if m.group(2):
            lo.append(-float(m.group(2))), hi.append(float(m.group(2)))
        else:
            lo.append(float(m.group(3))), hi.append(float(m.group(4)))
    speeds = re.search(r"Max joint speeds IRB 120T \(deg/s\): ([\d, ]+)", text).group(1)
    speeds = [float(s) for s in speeds.split(",")]
    assert len(lo) == 6 and len(speeds) == 6
    # The MJCF writes radians to 8 decimals: 4e-9 rad, 2.4e-7 deg (float32's resolution is 2.4e-7 rad).
    np.testing.assert_allclose(np.rad2deg(mj.jnt_range[2:, 0]), lo, atol=1e-6)
    np.testing.assert_allclose(np.rad2deg(mj.jnt_range[2:, 1]), hi, atol=1e-6)
    np.testing.assert_allclose(np.rad2deg(mj.actuator_ctrlrange[2:, 1]), speeds, atol=1e-6)
    masses = re.search(r"URDF masses \(kg\): base ([\d.]+), links ([\d.,\s]+)", text)
    ref = [float(masses.group(1))] + [float(x) for x in re.findall(r"\d+\.\d+", masses.group(2))]
    got = [mj.body(b).mass[0] for b in ("base_link", "link_1", "link_2", "link_3", "link_4", "link_5", "link_6")]
    np.testing.assert_allclose(got, ref)
    for joint, offset in _reference_offsets().items():
        np.testing.assert_allclose(mj.body(mj.joint(joint).bodyid[0]).pos, offset, atol=1e-12, err_msg=joint)
    # The paddle: the blade's centre half a blade length past the end of seed 000's extension.
    ext_m = float(re.search(r"on a ([\d.]+) mm extension", text).group(1)) / 1000
    np.testing.assert_allclose(mj.body("paddle").pos, [ext_m + mj.geom("paddle_blade").size[0], 0, 0], atol=1e-9)


def test_timestep_is_policy_step_over_substeps(mj, limits_file):
    assert mj.opt.timestep == pytest.approx(1 / limits_file["policy_rate_hz"] / limits_file["substeps_per_policy_step"],
                                            rel=1e-6)
    assert mj.opt.solver == mujoco.mjtSolver.mjSOL_NEWTON
    assert mj.opt.disableflags & mujoco.mjtDisableBit.mjDSBL_EULERDAMP


def _rot_z(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_zero_pose_flange_where_link_offsets_say(mj, mjx_kin):
    """By hand: base at the placement (the carriage's position, assets/README.md "Placement"), arm
    frame turned +90 deg about z, upright arm with REFERENCE.md's j2..j4 offsets stacked on z and
    j5, j6 offsets along the arm's x."""
    off = _reference_offsets()
    arm = np.sum([off[j] for j in ("j1", "j2", "j3", "j4", "j5", "j6")], axis=0)  # (0.374, 0, 0.63)
    expected = mj.body("gantry_x_carriage").pos + _rot_z(np.pi / 2) @ arm
    pos, rot = (np.asarray(x) for x in mjx_kin["flange"])
    np.testing.assert_allclose(pos[0], expected, atol=1e-3)
    np.testing.assert_allclose(rot[0], _rot_z(np.pi / 2), atol=1e-5)
    # Moving the gantry moves the flange by exactly that much along world x and y.
    np.testing.assert_allclose(pos[1], expected + [*GANTRY_SHIFT_M, 0], atol=1e-3)


def test_plain_chain_equals_mjx_kinematics(mj, mjx_kin):
    lim = robot.default_limits()
    qs = mjx_kin["qs"]
    pos_mjx, rot_mjx = mjx_kin["paddle"]
    pos_ch, rot_ch = jax.jit(jax.vmap(lambda q: robot.chain_paddle_pose(lim.chain, q)))(qs)
    np.testing.assert_allclose(np.asarray(pos_ch), np.asarray(pos_mjx), atol=1e-5)
    np.testing.assert_allclose(np.asarray(rot_ch), np.asarray(rot_mjx), atol=1e-5)
    # numpy evaluates the same chain (the exporter's port).
    lim_np = jax.tree.map(np.asarray, lim)
    p_np, _ = robot.chain_paddle_pose(lim_np.chain, np.asarray(qs[0], np.float64), xp=np)
    np.testing.assert_allclose(p_np, np.asarray(pos_mjx[0]), atol=1e-5)
    # The paddle centre is the extension + half a blade out along the flange x axis, and the
    # blade plane holds that axis (face normal perpendicular to it).
    reach = mj.body("paddle").pos[0]                     # extension + half a blade
    f_pos, f_rot = jax.vmap(lambda q: robot.chain_flange_pose(lim.chain, q))(qs)
    arm = np.asarray(pos_ch - f_pos)
    tool_x = np.asarray(f_rot[:, :, 0])
    np.testing.assert_allclose(np.einsum("ni,ni->n", arm, tool_x),
                               reach, atol=1e-5)
    np.testing.assert_allclose(np.linalg.norm(arm, axis=-1), reach, atol=1e-5)
    np.testing.assert_allclose(np.einsum("ni,ni->n", np.asarray(rot_ch[:, :, 2]), tool_x), 0, atol=1e-5)


def test_chain_products_are_a_speed_switch_only(mjx_kin):
    """KinematicChain.products (the rally env's speed.chain_products): broadcast multiply-adds and
    `@` give the same poses and velocities; "auto" is `@` on the CPU; a bad value names the field."""
    from ttjax.errors import InputError

    lim = robot.default_limits()
    qs = mjx_kin["qs"]
    assert lim.chain.products == "auto" and robot.resolve_products("auto") == "matmul"   # the CPU's rule
    out = {}
    for products in robot.CHAIN_PRODUCTS:
        chain = lim.chain.replace(products=products)
        pose = jax.jit(jax.vmap(lambda q: robot.chain_paddle_pose(chain, q)))(qs)
        vel = jax.jit(jax.vmap(lambda q: robot.chain_paddle_velocity(chain, q, HOME_QD)))(qs)
        out[products] = jax.tree.map(np.asarray, (pose, vel))
    for products in ("broadcast", "matmul"):
        jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, atol=1e-6), out[products], out["auto"])
    with pytest.raises(InputError, match="chain_products.*one of"):
        robot.chain_paddle_pose(lim.chain.replace(products="fast"), qs[0])


def test_paddle_velocity_matches_finite_difference(mjx_kin):
    lim = robot.default_limits()
    q, qd = robot.home_q(), HOME_QD
    vel, ang = mjx_kin["velocity"]
    vel_c, ang_c = jax.jit(lambda q, qd: robot.chain_paddle_velocity(lim.chain, q, qd))(q, qd)
    np.testing.assert_allclose(np.asarray(vel_c), np.asarray(vel), atol=1e-4)
    np.testing.assert_allclose(np.asarray(ang_c), np.asarray(ang), atol=1e-4)
    # Central differences in float64 numpy on the same chain.
    lim_np = jax.tree.map(lambda a: np.asarray(a, np.float64) if np.ndim(a) else a, lim)
    h = 1e-5
    q_np, qd_np = np.asarray(q, np.float64), np.asarray(qd, np.float64)
    p1, r1 = robot.chain_paddle_pose(lim_np.chain, q_np + h * qd_np, xp=np)
    p0, r0 = robot.chain_paddle_pose(lim_np.chain, q_np - h * qd_np, xp=np)
    np.testing.assert_allclose(np.asarray(vel), (p1 - p0) / (2 * h), atol=2e-3)
    w_fd = rotation.vee_over_dt(r0, r1, 2 * h, np)  # r1 r0^T ~ exp([w]x 2h)
    np.testing.assert_allclose(np.asarray(ang), w_fd, atol=2e-3)
    assert np.linalg.norm(w_fd) > 1.0  # the check is not vacuous


def test_home_pose_is_a_forehand_ready_pose():
    lim = robot.default_limits()
    q = robot.home_q()
    assert np.all(np.asarray(q) >= np.asarray(lim.q_min)) and np.all(np.asarray(q) <= np.asarray(lim.q_max))
    pos, rot = robot.chain_paddle_pose(lim.chain, q)
    assert float(pos[0]) > 0.1             # on the robot's forehand (+x) side
    assert float(pos[1]) < -1.37           # behind the end line
    assert 0.1 < float(pos[2]) < 0.6       # above the table, in the height band of incoming balls
    assert float(rot[1, 2]) > 0.9          # face toward the opponent


def test_mjx_import_keeps_stdout_clean():
    """mujoco.mjx prints "Failed to import warp" on stdout where warp is absent; ttjax imports it
    through ttjax.robot.model.mjx_module, which sends that to stderr, so `--json` output stays one object."""
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", "from ttjax.robot.model import mjx_module; m = mjx_module(); "
                          "print('mjx' if hasattr(m, 'put_model') else 'no mjx')"],
                         capture_output=True, text=True, timeout=120, check=True)
    assert out.stdout == "mjx\n", out.stdout
