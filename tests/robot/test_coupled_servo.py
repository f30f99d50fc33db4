"""The coupled servo model (servo_model.json format 2, issue 34): the chain's M(q) against MuJoCo's, the step
against plain MuJoCo of the MJCF, the file's round trip and errors, and the rally env stepping it.

Default tier: M(q) (one compile), the step against MuJoCo (one compile), the file, the env (one compile of a
2-env reset + 12 steps): ~30 s cold on the 2-core VM. Long tier (TTJAX_SLOW_TESTS=1): `ttjax sysid-robot
--coupled` on dynamics-mode logs (the MJCF's own servo, injected delays) returns the delays and the MJCF's step,
writes format 2, and the env loads it.
"""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import robot
from ttjax.errors import InputError
from ttjax.robot.inertia import default_chain_inertia, mass_matrix, spd_inverse
from ttjax.robot.servo import (COUPLED_MODEL_FORMAT, CoupledServoParams, coupled_servo_step, delayed_commands,
                               load_servo_params, save_coupled_model)
from ttjax.sysid_robot import coupled as C

DELAYS_S = np.asarray([0.012, 0.008, 0.015, 0.010, 0.020, 0.007, 0.013, 0.018])


def _nominal(delay_s=DELAYS_S, spread_s=0.0, slew=None) -> CoupledServoParams:
    """The MJCF's own servo as a coupled model: its kp, kv, the published limits (slew: 1000 x, i.e. none)."""
    lim = robot.default_limits()
    kp, c = C.nominal_gains()
    f32 = lambda a: jnp.asarray(np.broadcast_to(np.asarray(a, np.float64), (8,)), jnp.float32)  # noqa: E731
    return CoupledServoParams(kp=f32(kp), c=f32(c), delay_s=f32(delay_s), delay_spread_s=f32(spread_s),
                              slew_qdd_max=f32(np.asarray(lim.qdd_max) * (1000.0 if slew is None else slew)),
                              qd_max=f32(lim.qd_max))


def test_mass_matrix_is_mujocos():
    lim = robot.default_limits()
    rng = np.random.default_rng(0)
    lo, hi = np.asarray(lim.q_min), np.asarray(lim.q_max)
    poses = np.stack([np.asarray(robot.home_q())] + [lo + rng.uniform(size=8) * (hi - lo) for _ in range(3)])
    ours = np.asarray(jax.jit(jax.vmap(lambda q: mass_matrix(lim.chain, default_chain_inertia(), q)))(
        jnp.asarray(poses, jnp.float32)))
    theirs = np.linalg.inv(C.inverse_mass_matrices(poses))            # mj_fullM, armature included
    np.testing.assert_allclose(ours, theirs, atol=1e-5 * np.abs(theirs).max())
    assert np.abs(theirs[0] - np.diag(np.diag(theirs[0]))).max() > 0.1   # coupled: off-diagonal terms there
    inv = np.asarray(jax.jit(jax.vmap(spd_inverse))(jnp.asarray(ours)))
    minv = C.inverse_mass_matrices(poses)
    np.testing.assert_allclose(inv, minv, atol=1e-5 * np.abs(minv).max())


def test_coupled_step_is_the_mjcf_servo():
    """coupled_servo_step with M(q) at each step's pose (as the env steps it), the MJCF's kp, kv and the delays,
    against plain MuJoCo of the MJCF (dynamics mode, 0.5 ms steps): a 15 % step of gantry_y and of j2 at home,
    the stepped joint and a neighbour it moves through the chain's coupling."""
    from ttjax.sysid_robot import record, steps

    lim, q0 = robot.default_limits(), np.asarray(robot.home_q())
    tick = 0.004
    sc = steps.step_commands(lim, tick)[[1, 3]] * 7.5                 # 15 % of the speed limit
    lg = record.dynamics_log(sc, q0, delay_s=DELAYS_S, dt_s=tick, n_substeps=8, backend="mujoco")
    params = _nominal()
    u = delayed_commands(jnp.asarray(sc), jnp.asarray(DELAYS_S, jnp.float32), tick)

    @jax.jit
    def run(u):
        def one(seq):
            def step(c, ui):
                c = coupled_servo_step(params, lim, default_chain_inertia(), *c, ui, tick)
                return c, c[:2]
            z = jnp.zeros(8, jnp.float32)
            return jax.lax.scan(step, (jnp.asarray(q0, jnp.float32), z, z, z), seq)[1]
        return jax.vmap(one)(u)

    q, qd = (np.asarray(a) for a in run(u))
    for e, (j, other) in enumerate(((1, 3), (3, 4))):
        amp = float(sc[e, -1, j])
        np.testing.assert_allclose(qd[e, :-1, j], lg.qd[e, 1:, j], atol=0.02 * amp)
        assert np.abs(lg.qd[e, :, other]).max() > 0.01 * amp                    # the coupling is there ...
        np.testing.assert_allclose(qd[e, :-1, other], lg.qd[e, 1:, other], atol=0.02 * amp)   # ... and modelled
        np.testing.assert_allclose(q[e, :-1, j], lg.q[e, 1:, j], atol=0.01 * np.abs(lg.q[e, :, j] - q0[j]).max())


def test_format2_file_round_trip_and_errors(tmp_path):
    path = tmp_path / "servo_model.json"
    params = _nominal(spread_s=0.001)
    save_coupled_model(path, params, provenance={"how": "test"}, per_joint_extra={"j1": {"kp_over_mjcf": 1.0}})
    back = load_servo_params(path)
    assert back.coupled and not back.second_order and back.has_delay
    for k in ("kp", "c", "delay_s", "delay_spread_s", "slew_qdd_max", "qd_max"):
        np.testing.assert_array_equal(np.asarray(getattr(back, k)), np.asarray(getattr(params, k)))
    good = json.loads(path.read_text())
    assert good["format"] == COUPLED_MODEL_FORMAT and good["joints"]["j1"]["kp_over_mjcf"] == 1.0
    for mutate, field in ((lambda m: m["joints"]["j2"].update(kp=-1.0), "joints.j2.kp"),
                          (lambda m: m["joints"]["j5"].pop("c"), "joints.j5.c"),
                          (lambda m: m["joints"]["gantry_x"].update(slew_qdd_max="fast"), "joints.gantry_x.slew_qdd_max"),
                          (lambda m: m["joints"].pop("j6"), "joints.j6.kp"),
                          (lambda m: m.update(format="ttjax.servo_model/3"), "format")):
        bad = json.loads(json.dumps(good))
        mutate(bad)
        path.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=f"{path}: field '{field}'"):
            load_servo_params(path)
    path.write_text(json.dumps(good))
    with pytest.raises(InputError, match="field 'format'"):        # a per-joint-only caller refuses it by name
        load_servo_params(path, coupled=False)


def test_rally_env_steps_the_format2_model(tmp_path):
    """RallyEnv(servo_model: a format-2 file) steps coupled_servo_step: its joints over 12 policy steps equal the
    model driven directly by the env's own safe commands through the env's delays (latency off, so the delay is
    the servo's; M(q)^-1 at each policy step's start pose), and they move the commanded way."""
    from envs.rally import RallyConfig, RallyEnv

    path = tmp_path / "servo_model.json"
    params = _nominal(slew=0.5)                    # the slew binds: half the published acceleration limit
    save_coupled_model(path, params, provenance={"how": "test"})
    env = RallyEnv(RallyConfig(kinematics="chain", servo_model=str(path), latency=False))
    assert env.servo_coupled and env.servo_delay and not env.servo_second
    cmd = jnp.asarray([0.3, -0.2, 0.4, -0.3, 0.3, 0.5, -0.4, 0.6])
    n_steps, sub = 12, env.n_substeps

    @jax.jit
    def run(key):
        s = env.reset(key)

        def body(s, _):
            s = env.step(s, cmd)
            return s, (s.data.q, s.data.cmd_prev)
        return s, jax.lax.scan(body, s, None, length=n_steps)[1]

    s, (q_env, safe) = jax.device_get(run(jax.random.PRNGKey(0)))
    assert s.data.servo_cmd is not None and np.all(np.isfinite(q_env))
    delay = np.asarray(s.info["servo_delay_s"])
    np.testing.assert_allclose(delay, DELAYS_S, atol=1e-7)                 # spread 0: the mean
    # The safe commands at the physics rate (each held over its policy step), after the zeros the env's command
    # line starts with, as the servo sees them.
    pad = 2 * sub
    physics = np.concatenate([np.zeros((pad, 8), np.float32), np.repeat(safe, sub, axis=0)])
    seen = delayed_commands(jnp.asarray(physics), jnp.asarray(delay), env.sim_dt)
    c = (jnp.asarray(env.q_home), jnp.zeros(8), jnp.zeros(8), jnp.zeros(8))
    q_direct = []
    for k, u in enumerate(seen):
        if k % sub == 0:             # M(q)^-1 at each policy step's start pose, held over its substeps
            minv = spd_inverse(mass_matrix(env.limits.chain, default_chain_inertia(), c[0]))
        c = coupled_servo_step(params, env.limits, default_chain_inertia(), *c, u, env.sim_dt, minv=minv)
        if k >= pad and (k - pad) % sub == sub - 1:
            q_direct.append(np.asarray(c[0]))
    np.testing.assert_allclose(q_env, np.asarray(q_direct), atol=2e-6)
    moved = q_env[-1] - np.asarray(env.q_home)
    assert np.all(np.sign(moved) == np.sign(np.asarray(cmd))), moved


@pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier: the coupled fit takes minutes")
def test_coupled_fit_on_dynamics_mode_logs_returns_the_mjcf_servo(tmp_path):
    """Dynamics-mode logs (plain MuJoCo of the MJCF: its own servos, the chain's coupling, no slew binding, no
    friction) with injected delays: `ttjax sysid-robot --coupled` writes format 2 whose delays are the injected ones
    within 10 %, whose step at the reference pose (as the env steps it) has the MJCF's own step's first-order time
    constant within 10 %, held out within a third of the default surrogate's; the rally env loads it."""
    from envs.rally import RallyConfig, RallyEnv
    from ttjax.cli import main as cli_main
    from ttjax.robot.joint_log import write_joint_log
    from ttjax.sysid_robot import loaded, record, steps

    lim, q0 = robot.default_limits(), robot.home_q()
    tick = 0.004
    cmds = record.commands(lim, q0, 0, 4, 1.2, extra_step_fractions=(0.1, 0.2), extra_stair_fractions=(0.08,))
    log = record.dynamics_log(cmds, q0, delay_s=DELAYS_S, n_substeps=8, backend="mujoco")
    csv = write_joint_log(tmp_path / "joints.csv", log.t_s, log.cmd, log.q, log.qd)
    out = tmp_path / "fit"
    assert cli_main(["sysid-robot", str(csv), "--out", str(out), "--coupled"]) == 0
    model = json.loads((out / "servo_model.json").read_text())
    assert model["format"] == COUPLED_MODEL_FORMAT and (out / "servo_model_per_joint.json").is_file()
    fitted = load_servo_params(out / "servo_model.json")
    np.testing.assert_allclose(np.asarray(fitted.delay_s), DELAYS_S, rtol=0.10)
    sc = steps.step_commands(lim, tick)
    mjcf = steps.step_time_constants(record.dynamics_log(sc, q0, dt_s=tick, n_substeps=8, backend="mujoco"), lim, tick)
    ours = loaded.step_response(fitted, lim, default_chain_inertia(), tick)
    for n in robot.JOINT_NAMES:
        assert abs(ours[n]["tau_s"] / mjcf[n]["tau_s"] - 1) <= 0.10, (n, ours[n], mjcf[n])
    report = json.loads((out / "report.json").read_text())
    assert report["summary"]["loaded_model"]["format"] == 2
    assert report["summary"]["loaded_model"]["holdout_q_over_default_max"] < 1 / 3
    env = RallyEnv(RallyConfig(servo_model=str(out / "servo_model.json"), kinematics="chain"))
    assert env.servo_coupled
