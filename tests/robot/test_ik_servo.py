"""IK reaches FK-sampled targets; the servo mode stays near the dynamics mode (mjx.step)
over typical command sequences; servo_step respects the limits; divergence is detected."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import batching, robot
from ttjax.robot.commands import safe_sequence, smooth_random_commands
from ttjax.robot.limits import read_limits_file
from ttjax.robot.servo import SERVO_PARAMS_PATH

POLICY_DT_S = 1 / read_limits_file()["policy_rate_hz"]
N_SUBSTEPS = read_limits_file()["substeps_per_policy_step"]
# Servo vs dynamics: the largest paddle-centre distance allowed over 1 s sequences. Measured
# (ttjax/data/servo_params.json validation, 2.4 s sequences): median 3 mm, max 15 mm.
SERVO_GAP_MAX_M = 0.03


@pytest.fixture(scope="module")
def lim():
    return robot.default_limits()


def test_ik_reaches_fk_sampled_targets(lim):
    """Targets = paddle poses of random q in the inner 80 % of the joint ranges; IK from
    home (plus 3 random starts) must bring the paddle within 1 cm, normal within 0.1 rad."""
    n = 48
    k_q, k_s = jax.random.split(jax.random.PRNGKey(11))
    mid, half = (lim.q_max + lim.q_min) / 2, (lim.q_max - lim.q_min) / 2
    q_true = jax.random.uniform(k_q, (n, 8), minval=mid - 0.8 * half, maxval=mid + 0.8 * half)

    @jax.jit
    def solve(q_true, key):
        pos, rot = jax.vmap(lambda q: robot.chain_paddle_pose(lim.chain, q))(q_true)
        starts = jax.random.uniform(key, (n, 3, 8), minval=0.6 * lim.q_min, maxval=0.6 * lim.q_max)
        starts = jnp.concatenate([jnp.tile(robot.home_q(), (n, 1, 1)), starts], axis=1)
        res = jax.vmap(lambda p, nrm, s: robot.ik_multistart(lim, p, nrm, s, pos_tol_m=0.01,
                                                             normal_tol_rad=0.1))(pos, rot[:, :, 2], starts)
        pos_ik, rot_ik = jax.vmap(lambda q: robot.chain_paddle_pose(lim.chain, q))(res.q)
        return res, jnp.linalg.norm(pos_ik - pos, axis=-1)

    res, err = solve(q_true, k_s)
    success = np.asarray(res.success)
    assert np.all(np.asarray(res.q) >= np.asarray(lim.q_min) - 1e-6)
    assert np.all(np.asarray(res.q) <= np.asarray(lim.q_max) + 1e-6)
    np.testing.assert_allclose(np.asarray(err), np.asarray(res.pos_err_m), atol=1e-5)   # flag is honest
    assert success.mean() >= 0.95, f"IK success {success.mean():.3f}"
    assert np.all(np.asarray(err)[success] <= 0.01)


def test_servo_step_respects_limits(lim):
    params = robot.load_servo_params()
    q = jnp.tile(robot.home_q(), (64, 1))
    qd = jnp.zeros_like(q)
    cmd = jax.random.uniform(jax.random.PRNGKey(2), q.shape, minval=-5 * lim.qd_max, maxval=5 * lim.qd_max)
    step = jax.jit(jax.vmap(lambda a, b, c: robot.servo_step(params, lim, a, b, c, POLICY_DT_S)))
    qs, qds = [], []
    for _ in range(60):  # a test loop over steps (not a hot path): 0.8 s of bang-bang commands
        q_new, qd_new = step(q, qd, cmd)
        # Acceleration-limited, except the documented hard stop of a joint that hit its limit.
        at_limit = (np.asarray(q_new) >= np.asarray(lim.q_max) - 1e-6) | (np.asarray(q_new) <= np.asarray(lim.q_min) + 1e-6)
        change = np.abs(np.asarray(qd_new - qd))
        assert np.all(change[~at_limit] <= np.broadcast_to(np.asarray(lim.qdd_max), change.shape)[~at_limit]
                      * POLICY_DT_S * (1 + 1e-5))
        q, qd = q_new, qd_new
        qs.append(np.asarray(q)), qds.append(np.asarray(qd))
    assert np.all(np.abs(np.stack(qds)) <= np.asarray(lim.qd_max) * (1 + 1e-6))
    assert np.all(np.stack(qs) <= np.asarray(lim.q_max) + 1e-6) and np.all(np.stack(qs) >= np.asarray(lim.q_min) - 1e-6)
    assert np.any(np.isclose(np.stack(qs), np.asarray(lim.q_max), atol=1e-6))  # limits were reached


def test_servo_params_file_names_its_method():
    raw = json.loads(SERVO_PARAMS_PATH.read_text())
    assert "how" in raw and set(raw["tau_s"]) == set(robot.JOINT_NAMES)


# Long tier (session 31, for the 10-minute suite: 24 s, mostly the mjx.step compile); the default tier
# steps the dynamics mode in the rally env (tests/envs/test_env_modes.py).
@pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
def test_servo_mode_tracks_dynamics_mode(lim):
    """1 s at 75 Hz of smooth random commands (half speed, safe along their ideal path) from
    home: the servo mode's paddle stays within SERVO_GAP_MAX_M of the mjx.step dynamics mode."""
    mx = robot.load_mjx()
    params = robot.load_servo_params()
    n_seq, n_steps = 3, int(round(1.0 / POLICY_DT_S))
    q0 = robot.home_q()

    @jax.jit
    def both(keys):
        raw = jax.vmap(lambda k: smooth_random_commands(k, lim, n_steps, POLICY_DT_S))(keys)
        cmds, _ = jax.vmap(lambda r: safe_sequence(lim, q0, r, POLICY_DT_S))(raw)

        def dyn(seq):
            def body(d, c):
                d = robot.dynamics_step(mx, d, c, N_SUBSTEPS)
                return d, (d.qpos, robot.physics_diverged(d))
            # batched_like: the carry batched from the start, so the mjx.step body is batched once
            return jax.lax.scan(body, batching.batched_like(seq, robot.make_dynamics_data(mx, q0)), seq)[1]

        def servo(seq):
            def body(s, c):
                s = robot.servo_step(params, lim, s[0], s[1], c, POLICY_DT_S)
                return s, s[0]
            return jax.lax.scan(body, (q0, jnp.zeros(8)), seq)[1]

        q_dyn, diverged = jax.vmap(dyn)(cmds)
        q_srv = jax.vmap(servo)(cmds)
        paddle = jax.vmap(jax.vmap(lambda q: robot.chain_paddle_pose(lim.chain, q)[0]))
        return jnp.linalg.norm(paddle(q_dyn) - paddle(q_srv), axis=-1), diverged, jnp.abs(q_dyn - q0).max()

    gap, diverged, moved = both(jax.random.split(jax.random.PRNGKey(5), n_seq))
    assert not np.any(np.asarray(diverged))
    assert float(moved) > 0.2                      # the commands really moved the robot
    print(f"servo vs dynamics paddle gap: median {np.median(gap) * 1000:.1f} mm, max {np.max(gap) * 1000:.1f} mm")
    assert float(np.max(gap)) <= SERVO_GAP_MAX_M


def test_divergence_is_detected():
    mx = robot.load_mjx()
    d = robot.make_dynamics_data(mx, robot.home_q())
    assert not bool(robot.physics_diverged(d))
    assert bool(robot.physics_diverged(d.replace(qvel=d.qvel.at[3].set(jnp.nan))))
