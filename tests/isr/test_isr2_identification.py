"""The identification step of `ttjax isr2` (issue 35) without training: recordings where a fine-tuning
round leaves them (iter1/finetune/recordings/{ball,joints}.csv) go through `ttjax sysid` and
`ttjax sysid-robot` (their shared entry functions), and the next sim round's env config trains on the
fitted ball_model.json, servo_model.json and the fitted throws' spin. Plus the paired interval of
the final comparison.

Default tier. The recordings are stand-ins with a known truth: the ball tracks are ttjax.sysid.synth's
throws in a cross wind (which the training default, the ISR ball, lacks), the joint log is the
pure-JAX servo surrogate with injected delays; their shapes are those of tests/sysid and
tests/robot/test_sysid_robot.py, and the ball fit runs at the 16 ms step of tests/sysid/test_loop.py's
LoopConfig (fit_step_ms: 16; the automatic choice would be 8 ms for 12 throws, a second set of kernels), so
the fits' kernels come from the shared compile cache.
"""

import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import ball, config, isr2, robot
from ttjax import human_models as hm
from ttjax.errors import InputError
from ttjax.robot.joint_log import write_joint_log
from ttjax.robot.servo import load_servo_params
from ttjax.sysid import synth
from ttjax.sysid_robot import record

slow = pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier (TTJAX_SLOW_TESTS=1)")
N_TRAJ = 12                                                        # tests/sysid/test_loop.py's
DELAYS_S = (0.004, 0.006, 0.011, 0.012, 0.0095, 0.013, 0.0137, 0.009)   # tests/robot/test_sysid_robot.py's


def _recordings(folder, wind_mps: float):
    """ball.csv (throws, in a cross wind of `wind_mps`, which the training default lacks: tests/sysid's
    "wind" case) and joints.csv (the servo with injected delays) where fine_tune writes them."""
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.002)
    params = params.replace(wind_mps=np.asarray([wind_mps, 0.0, 0.0], np.float32))
    traj = synth.record(model, params, synth.throws(N_TRAJ, 1, 0.0), synth.Rig(), 1)
    folder.mkdir(parents=True)
    synth.write_csv(traj, folder / "ball.csv")
    lim, q0 = robot.default_limits(), robot.home_q()
    cmds = record.commands(lim, q0, 0, 8, 1.2, safe=False)
    truth = load_servo_params().replace(delay_s=jnp.asarray(DELAYS_S, jnp.float32))
    log = record.surrogate_log(truth, lim, cmds, q0)
    write_joint_log(folder / "joints.csv", log.t_s, log.cmd, log.q, log.qd)


@pytest.mark.parametrize("wind_mps", [
    0.0,     # the ball at the training default: sysid stops at the noise floor after its baseline (~7 s)
    pytest.param(0.6, marks=slow),   # a wind: found, both errors cut (its screening round: ~50 s more)
])
def test_identification_step_feeds_the_next_sim_round(tmp_path, wind_mps):
    from ttjax.trainers import rally

    out = tmp_path / "run"
    cfg = config.from_dict(isr2.ISR2Config, {
        "env": {"kinematics": "chain", "throw_spin": "player"},
        "identification": {"enabled": True, "sysid": {"folds": 3, "search_trajectories": N_TRAJ, "max_rounds": 2,
                                                    "fit_step_ms": 16}}},
        file="test")
    # Nothing recorded (a SimReality round): skipped, and said so; the next round's env is unchanged.
    skipped = isr2.identify(cfg, out, 1, None, log=lambda m: None)
    assert "skipped" in skipped and isr2.next_env(skipped) == {}
    (out / "iter1" / "identification" / "identification.json").unlink()

    _recordings(out / "iter1" / "finetune" / "recordings", wind_mps)
    # A robot identification run's log (where CellReality.record_excitation writes it): it joins play's.
    lim, q0 = robot.default_limits(), robot.home_q()
    cmds = record.commands(lim, q0, 1, 4, 1.2, safe=False)
    truth = load_servo_params().replace(delay_s=jnp.asarray(DELAYS_S, jnp.float32))
    ex = record.surrogate_log(truth, lim, cmds, q0)
    write_joint_log(out / "iter1" / "finetune" / "excitation" / "joints.csv", ex.t_s, ex.cmd, ex.q, ex.qd,
                    episode=[150_000 + i for i in range(len(ex.t_s))])
    logs = []
    res = isr2.identify(cfg, out, 1, None, log=logs.append)
    assert res["identification_runs"] == [str(out / "iter1" / "finetune" / "excitation" / "joints.csv")]
    play_ticks = sum(1 for _ in open(out / "iter1" / "finetune" / "recordings" / "joints.csv")) - 1
    assert res["joint_ticks"] == play_ticks + ex.t_s.size
    assert any(m.startswith("[sysid] baseline held-out") for m in logs)      # the CLI's own messages
    sy, ro = res["sysid"], res["robot"]
    assert not sy["before"]["effects"] and sy["after"]["holdout_mm"] <= sy["before"]["holdout_mm"]
    if wind_mps:   # the fit names the wind and cuts the errors against the training default
        assert sy["after"]["effects"] == ["wind"], sy
        assert sy["after"]["forecast_mm"] < 0.5 * sy["before"]["forecast_mm"], sy
    else:          # nothing to find: no effect, the errors at the noise floor
        assert sy["after"]["effects"] == [] and sy["after"]["holdout_mm"] < 1.3 * sy["noise_floor_mm"], sy
    assert res["spin"] is None            # no free spin in the fit: the human model keeps the default spin
    # No racket in these tracks: the paddle's restitution stays the prior, said so, and the next round's
    # ball model is the sysid fit's.
    assert res["racket"]["identified"] is False and res["racket"]["value"] == res["racket"]["prior"], res["racket"]
    fitted_doc = json.loads((out / "iter1" / "identification" / "sysid" / "ball_model.json").read_text())
    written = json.loads(open(res["ball_model"]).read())
    assert (written["model"], written["params"]) == (fitted_doc["model"], fitted_doc["params"])
    # The robot: the injected delays are found; the tracking error falls on every joint.
    fitted = load_servo_params(res["servo_model"])
    np.testing.assert_allclose(np.asarray(fitted.delay_s), DELAYS_S, atol=0.0015)
    assert all(ro["after_q_rmse"][j] < ro["before_q_rmse"][j] for j in robot.JOINT_NAMES)
    assert json.loads((out / "iter1" / "identification" / "identification.json").read_text()) == \
        json.loads(json.dumps(res))
    # Resumable: a second call reads the finished step.
    assert isr2.identify(cfg, out, 1, None, log=lambda m: None) == json.loads(json.dumps(res))

    # The next sim round: the fitted files in its env config, and a human model with measured spin
    # (spin_distribution_doc of fitted spins; here drawn, the wind fit has none) that its throws carry.
    spins = np.random.default_rng(0).normal([0.0, -20.0, 5.0], [15.0, 25.0, 10.0], (40, 3))
    spin_doc = isr2.spin_distribution_doc(spins, "test")
    env_over = isr2.next_env(res)
    assert env_over == {"ball_model": res["ball_model"], "servo_model": res["servo_model"]}
    pm = isr2.write_player_model_with_spin(tmp_path / "pm.yaml", "player3", [hm.seed_tables()["player3_M0"]], [],
                                           spin_doc)
    dist = f"file:{pm.resolve()}"
    rcfg = isr2._rally_cfg(cfg, dist, cfg.sim_learner, 1, env_over)
    assert rcfg.env["ball_model"] == res["ball_model"] and rcfg.env["servo_model"] == res["servo_model"]
    env = rally.make_env(rcfg, dist)
    fitted_model, _ = ball.load_model(res["ball_model"])
    assert env.ball_model == fitted_model
    np.testing.assert_allclose(np.asarray(env.servo_params.delay_s), np.asarray(fitted.delay_s))
    q = np.asarray(env.throw_spin.quantiles_radps)
    np.testing.assert_allclose(q[:, 1], spin_doc["quantiles_radps"]["y"], atol=1e-3)
    np.testing.assert_allclose(np.median(spins, 0), q[np.argmin(np.abs(np.asarray(env.throw_spin.levels) - 0.5))],
                               atol=1e-3)


def test_identification_options_are_checked_by_name():
    for key, bad in (("excitation", {"episode": 4}), ("sysid_robot", {"coupld": True})):
        with pytest.raises(ValueError, match=f"identification.{key}: unknown option"):
            config.from_dict(isr2.ISR2Config, {"identification": {"enabled": True, key: bad}}, file="test")


def test_paired_difference_interval():
    rng = np.random.default_rng(0)
    same = rng.random(200) < 0.4
    p = isr2.paired_difference(same, same)
    assert p["difference"] == 0 and p["ci95"][0] <= 0 <= p["ci95"][1] and not p["excludes_zero"]
    a, b = np.ones(50, bool), np.zeros(50, bool)
    p = isr2.paired_difference(a, b)
    assert p["difference"] == 1 and p["excludes_zero"] and p["ci95"][1] == 1.0
    # Swapping the two negates the interval; positively correlated pairs give a narrower interval
    # than the same margins unpaired.
    x = rng.random(300) < 0.5
    y = np.where(rng.random(300) < 0.8, x, rng.random(300) < 0.5)
    pxy, pyx = isr2.paired_difference(x, y), isr2.paired_difference(y, x)
    np.testing.assert_allclose(pxy["ci95"], [-pyx["ci95"][1], -pyx["ci95"][0]], atol=1e-12)
    unpaired = isr2.paired_difference(x, rng.permutation(y))
    assert np.diff(pxy["ci95"])[0] < np.diff(unpaired["ci95"])[0]
    # Coverage near 95 % for correlated pairs (rates 0.6 and 0.5, n = 200).
    hits = 0
    for _ in range(400):
        u = rng.random(200)
        a = u < 0.6
        b = np.where(rng.random(200) < 0.5, u < 0.5, rng.random(200) < 0.5)
        lo, hi = isr2.paired_difference(a, b)["ci95"]
        hits += lo <= 0.1 <= hi
    assert 0.92 <= hits / 400 <= 0.99, hits
    with pytest.raises(InputError):
        isr2.paired_difference(np.ones(3), np.ones(4))
