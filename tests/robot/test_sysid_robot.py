"""`ttjax sysid-robot`: the control (logs of the default surrogate: its parameters back, no term), an
injected delay recovered through the CLI (servo_model.json, report.json, residual PNGs; the rally env's
config loads the model), bad logs (exit 2, one line naming file, line and field, nothing written).

Default tier: logs from the pure-JAX surrogate (ttjax.sysid_robot.record.surrogate_log, commands without
the safety layer's compile), one shape of windows so the fit compiles once. Long tier
(TTJAX_SLOW_TESTS=1): dynamics-mode logs from mjx.step with an injected delay.
"""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import robot
from ttjax.cli import main as cli_main
from ttjax.robot.joint_log import JointLog, write_joint_log
from ttjax.robot.servo import load_servo_params
from ttjax.sysid_robot import identify, record

DELAYS_S = (0.004, 0.006, 0.011, 0.012, 0.0095, 0.013, 0.0137, 0.009)   # not multiples of the 4 ms tick
N_RANDOM, DURATION_S = 8, 1.2
EXTRA_STEPS = (0.08, 0.12)   # with the 15 % steps: three single-joint episodes per joint, the single-joint test runs


@pytest.fixture(scope="module")
def setup():
    lim, q0 = robot.default_limits(), robot.home_q()
    cmds = record.commands(lim, q0, 0, N_RANDOM, DURATION_S, safe=False, extra_step_fractions=EXTRA_STEPS)
    return lim, q0, cmds, load_servo_params()


def _write(log: JointLog, path):
    return write_joint_log(path, log.t_s, log.cmd, log.q, log.qd)


def test_control_returns_the_default_surrogate_and_adds_no_term(setup):
    lim, q0, cmds, default = setup
    ident = identify.identify(record.surrogate_log(default, lim, cmds, q0), progress=lambda m: None)
    assert not ident.final.terms.any(), ident.final.terms
    sj = ident.single   # the single-joint second-order test ran (gantry_y's episodes share a fold here), took none
    assert sj["tested"].sum() >= 7 and not sj["taken"].any() and not sj["kept"].any(), (sj["tested"], sj["z"], sj["gain"])
    p = ident.params
    np.testing.assert_allclose(np.asarray(p.tau_s), np.asarray(default.tau_s), rtol=0.01)
    assert np.all(np.asarray(p.delay_s) < 0.0002)                       # < 5 % of a tick
    assert np.all(np.asarray(p.delay_spread_s) == 0) and p.wn_radps is None
    np.testing.assert_array_equal(np.asarray(p.qd_max), np.asarray(lim.qd_max))
    np.testing.assert_array_equal(np.asarray(p.qdd_max), np.asarray(lim.qdd_max))


def test_injected_delay_recovered_through_the_cli(setup, tmp_path, capsys):
    from envs.rally import RallyConfig, RallyEnv

    lim, q0, cmds, default = setup
    truth = default.replace(delay_s=jnp.asarray(DELAYS_S, jnp.float32))
    csv = _write(record.surrogate_log(truth, lim, cmds, q0), tmp_path / "joints.csv")
    out = tmp_path / "fit"
    assert cli_main(["sysid-robot", str(csv), "--out", str(out)]) == 0
    files = sorted(f.name for f in out.iterdir())
    assert files == sorted(["servo_model.json", "report.json"] + [f"residual_{n}.png" for n in robot.JOINT_NAMES])
    fitted = load_servo_params(out / "servo_model.json")
    np.testing.assert_allclose(np.asarray(fitted.delay_s), DELAYS_S, rtol=0.10)
    np.testing.assert_allclose(np.asarray(fitted.tau_s), np.asarray(default.tau_s), rtol=0.02)
    report = json.loads((out / "report.json").read_text())
    assert report["summary"]["final_over_default_q_max"] < 1 / 3
    assert all(report["per_joint"][n]["terms"] == [] for n in robot.JOINT_NAMES)
    env = RallyEnv(RallyConfig(servo_model=str(out / "servo_model.json"), kinematics="chain"))
    assert env.servo_delay and not env.servo_second
    np.testing.assert_allclose(np.asarray(env.servo_params.delay_s), np.asarray(fitted.delay_s))
    assert env.cmd_rows > RallyEnv(RallyConfig(kinematics="chain")).cmd_rows


def _good_rows(setup, tmp_path):
    lim, q0, cmds, default = setup
    path = _write(record.surrogate_log(default, lim, cmds[:2], q0), tmp_path / "good.csv")
    return path.read_text().splitlines()


def _bad(lines, setup):
    header, rows = lines[0], lines[1:]
    cols = header.split(",")
    col = {c: i for i, c in enumerate(cols)}

    def put(row, name, value):
        f = row.split(",")
        f[col[name]] = value
        return ",".join(f)
    return {
        "not_a_number": ([header] + rows[:5] + [put(rows[5], "qd_j2", "fast")] + rows[6:], 7, "qd_j2"),
        "missing_column": ([",".join(c for c in cols if c != "cmd_j4")] + [
            ",".join(v for i, v in enumerate(r.split(",")) if i != col["cmd_j4"]) for r in rows], 1, "cmd_j4"),
        "time_in_ms": ([header] + [put(r, "t", str(float(r.split(",")[col["t"]]) * 1000)) for r in rows], None, "t"),
        "gap_in_time": ([header] + rows[:40] + [put(r, "t", str(float(r.split(",")[col["t"]]) + 0.05))
                                                for r in rows[40:300]] + rows[300:], 42, "t"),
        "degrees_for_radians": ([header] + [put(r, "q_j5", str(np.rad2deg(float(r.split(",")[col["q_j5"]]))))
                                            for r in rows], None, "q_j5"),
        "too_few_episodes": ([header] + rows, None, None),
    }


@pytest.mark.parametrize("case", ["not_a_number", "missing_column", "time_in_ms", "gap_in_time",
                                  "degrees_for_radians", "too_few_episodes"])
def test_bad_log_is_one_line_exit_2_nothing_written(setup, tmp_path, capsys, case):
    lines, line, field = _bad(_good_rows(setup, tmp_path), setup)[case]
    csv = tmp_path / f"{case}.csv"
    csv.write_text("\n".join(lines) + "\n")
    out = tmp_path / "out"
    capsys.readouterr()
    assert cli_main(["sysid-robot", str(csv), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(csv) in err[0], err
    if line is not None:
        assert f"{csv}:{line}" in err[0], err
    if field is not None:
        assert f"field '{field}'" in err[0], err
    assert not out.exists() and sorted(p.name for p in tmp_path.iterdir()) == sorted(["good.csv", csv.name])


@pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier: mjx.step logs")
def test_injected_delay_on_dynamics_mode_logs(setup):
    """Dynamics-mode logs (the MJCF's step; mjx.step and plain MuJoCo agree) with and without an injected
    delay: the fitted delays differ by the injected ones within 10 % (the MJCF's own second-order lag shows
    as a delay of its own, 7-18 ms, at zero injection)."""
    lim, q0, _, _ = setup
    cmds = record.commands(lim, q0, 1, 8, 1.6)
    inj = np.asarray([0.012, 0.008, 0.015, 0.010, 0.020, 0.007, 0.013, 0.018], np.float32)
    mjx_log = record.dynamics_log(cmds[:2, :100], q0, delay_s=inj, n_substeps=3)
    mj_log = record.dynamics_log(cmds[:2, :100], q0, delay_s=inj, n_substeps=3, backend="mujoco")
    np.testing.assert_allclose(mjx_log.q, mj_log.q, atol=2e-3)
    # Like with like: the first-order-with-delay fit of both logs (the selection may add a second-order term
    # at zero injection, where the delay sits at its bound of 0, and not with the injected delay).
    fits = [identify.identify(record.dynamics_log(cmds, q0, delay_s=d, n_substeps=3, backend="mujoco"),
                              progress=lambda m: None).base.theta[:, 1] for d in (0.0, inj)]
    np.testing.assert_allclose(fits[1] - fits[0], inj, rtol=0.10)


def test_single_joint_windows():
    """A window is joint j's own where only j is commanded (others under 1 % of their speed limit over the
    window and its history) at 5-35 % of its speed limit, and j moves at the window's start."""
    from ttjax.sysid_robot.single import own_windows
    from ttjax.sysid_robot.windows import Windows

    qd_max = np.full(8, 4.0)
    cmd = np.zeros((5, 10, 8), np.float32)
    cmd[0, :, 2] = 0.5                        # j1 alone, 12 %: its own
    cmd[1, :, 2], cmd[1, 3, 4] = 0.5, 0.1     # j1 and, for one tick, j3 at 2.5 %: nobody's
    cmd[2, :, 5] = 0.01                       # j4 at 0.25 %: not excited
    cmd[3, :, 7] = 2.0                        # j6 at 50 %: past the linear range
    cmd[4, 6:, 0], cmd[4, :, 1] = -1.0, 0.03  # gantry_x at 25 %, gantry_y at 0.75 % (still): gantry_x's own
    qd = np.zeros((6, 11, 8), np.float32)
    qd[:, 0] = 0.3                            # every joint moving at the windows' first tick...
    qd[5, 0, 2] = 0.05                        # ... but j1 in window 5: from (near) rest, the friction's breakaway
    cmd = np.concatenate([cmd, cmd[:1]])
    w = Windows(q=None, qd=qd, qdd0=None, cmd=cmd, episode=np.arange(6), half=np.zeros(6), dt_s=0.004, history=2,
                n_episodes=6)
    expect = np.zeros((6, 8), bool)
    expect[0, 2] = expect[4, 0] = True
    np.testing.assert_array_equal(own_windows(w, qd_max), expect)


def test_servo_model_file_errors_name_the_field(setup, tmp_path):
    from ttjax.errors import InputError
    from ttjax.robot.servo import save_servo_model

    lim, _, _, default = setup
    path = tmp_path / "servo_model.json"
    save_servo_model(path, default.replace(delay_s=jnp.full(8, 0.01), wn_radps=jnp.zeros(8).at[2].set(80.0)), lim,
                     provenance={"how": "test"})
    back = load_servo_params(path)
    assert back.second_order and float(back.wn_radps[2]) == 80.0 and float(back.delay_s[0]) == pytest.approx(0.01)
    good = json.loads(path.read_text())
    for mutate, field in ((lambda m: m["joints"]["j3"].update(tau_s=-0.01), "joints.j3.tau_s"),
                          (lambda m: m["joints"].pop("j6"), "joints.j6.tau_s"),
                          (lambda m: m["joints"]["j1"].update(delay_s="fast"), "joints.j1.delay_s"),
                          (lambda m: m["joints"]["j2"].update(second_order={"wn_radps": 0}), "joints.j2.second_order"),
                          (lambda m: m.update(format="ttjax.servo_model/9"), "format")):
        bad = json.loads(json.dumps(good))
        mutate(bad)
        path.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=f"{path}: field '{field}'"):
            load_servo_params(path)


def test_the_fits_delay_is_the_env_command_lines_delay_and_first_order_steps_agree(setup):
    """delayed_commands (the fit, the recorders) reads a held command as ttjax.latency.read (the rally env's
    command line) does; servo_step_2nd with no second-order term is servo_step, bit for bit."""
    from ttjax import latency
    from ttjax.robot.servo import delayed_commands, servo_step, servo_step_2nd

    lim, q0, cmds, default = setup
    seq = jnp.asarray(cmds[0, :60])
    delay = jnp.asarray(DELAYS_S, jnp.float32)
    fit_view = np.asarray(delayed_commands(seq, delay, 0.004))
    line = latency.init_line(40, seq[0])
    env_view = []
    for c in seq:
        line = latency.push(line, c)
        env_view.append(np.asarray(latency.read(line, delay / 0.004)))
    np.testing.assert_allclose(fit_view[12:], np.asarray(env_view)[12:], atol=1e-6)
    p2 = default.replace(wn_radps=jnp.zeros(8))
    qd = jnp.asarray(cmds[0, 30]) * 0.5
    a = servo_step(default, lim, q0, qd, seq[31], 0.004)
    b = servo_step_2nd(p2, lim, q0, qd, jnp.zeros(8), seq[31], 0.004)
    assert all(np.array_equal(np.asarray(x), np.asarray(y)) for x, y in zip(a, b[:2]))


def test_coupled_model_is_the_mjcf_servo_through_the_mass_matrix():
    """ttjax.sysid_robot.coupled's linear model (M(q0)^-1 of the MJCF, its kp, kv, a delay, no slew binding)
    against plain MuJoCo of the same MJCF (dynamics mode, 0.5 ms steps, the same delay): a 3 % step of one joint
    at home, the stepped joint's qd and a neighbour's (moved only through the chain's coupling)."""
    from ttjax.sysid_robot import coupled as C
    from ttjax.sysid_robot import steps

    lim, q0 = robot.default_limits(), np.asarray(robot.home_q())
    tick, delay = 0.004, np.asarray(DELAYS_S)
    sc = steps.step_commands(lim, tick)[[1, 3]] * 1.5                       # gantry_y, j2 (the most coupled)
    lg = record.dynamics_log(sc, q0, delay_s=delay, dt_s=tick, n_substeps=8, backend="mujoco")
    n, length = sc.shape[:2]
    win = {"q": jnp.asarray(lg.q[:, :1].repeat(length + 1, 1), jnp.float32), "qd": jnp.zeros((n, length + 1, 8)),
           "qdd0": jnp.zeros((n, 8)), "cmd": jnp.asarray(np.concatenate([sc[:, :1] * 0, sc], 1), jnp.float32)}
    kp, c = C.nominal_gains()
    const = {"kp": jnp.asarray(kp, jnp.float32), "c": jnp.asarray(c, jnp.float32),
             "amax": jnp.asarray(lim.qdd_max, jnp.float32), "vmax": jnp.asarray(lim.qd_max, jnp.float32)}
    p = np.zeros((8, 4), np.float32)
    p[:, 2], p[:, 3] = delay, C.SLEW_BOUNDS[1]
    minv = jnp.asarray(C.inverse_mass_matrices(np.broadcast_to(q0, (n, 8))), jnp.float32)
    _, qd = C.simulate(jnp.asarray(p), minv, win, const, tick, 1)
    qd = np.asarray(qd)[:, :-1]
    for e, (j, other) in enumerate(((1, 3), (3, 4))):
        amp = float(sc[e, -1, j])
        np.testing.assert_allclose(qd[e, :, j], lg.qd[e, 1:, j], atol=0.02 * amp)
        assert np.abs(lg.qd[e, :, other]).max() > 0.01 * amp                    # the coupling is there ...
        np.testing.assert_allclose(qd[e, :, other], lg.qd[e, 1:, other], atol=0.02 * amp)   # ... and modelled


@pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier: a second identification")
def test_a_real_delay_spread_is_kept_where_the_held_out_error_earns_it(setup):
    """Logs of the surrogate whose delays differ by episode (2 ms spread, half a tick): the held-out test (each
    episode's half predicted with its other half's delay against the pooled one) takes the spread on every joint
    and reads it within 25 %; the control (no spread) keeps none (test_control_...)."""
    lim, q0, cmds, default = setup
    truth = default.replace(delay_s=jnp.asarray(DELAYS_S, jnp.float32), delay_spread_s=jnp.full(8, 0.002, jnp.float32))
    ident = identify.identify(record.surrogate_log(truth, lim, cmds, q0, seed=1), progress=lambda m: None)
    sp = ident.spread
    assert sp["kept"].all(), (sp["heldout_z"], sp["heldout_gain"], sp["p_value"])
    np.testing.assert_allclose(sp["spread_s"], 0.002, rtol=0.25)
