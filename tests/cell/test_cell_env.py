"""The robot cell (ttjax.cell): an episode runs on the MJX robot, both recorders write files that
`ttjax sysid`'s reader and the joint-log reader read back, a bad cell file is one error line, and
the training side sees recordings only (the hidden values change nothing it reads).

One compiled rollout (reset + lax.scan of the step, 3 envs) is shared by the default-tier tests;
the cell there runs its MJX robot with the analytic ball and recorded throws (compile time: the
MuJoCo ball and the launch solve are in the long tier, TTJAX_SLOW_TESTS=1).
"""

import os
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.cell import config as cellcfg
from ttjax.cell import recorders
from ttjax.cell.env import CellEnv
from ttjax.cli import main as cli_main
from ttjax.errors import InputError
from ttjax.robot import JOINT_NAMES, joint_log
from ttjax.sysid.io import load_csv

REPO = Path(__file__).resolve().parents[2]
RECORDED = REPO / "data" / "real" / "deepmind_ball_states"
FAST_CELL = ["ball.model=analytic", "ball.analytic_model=isr", f"throws.distribution=recorded:{RECORDED}"]
N_ENVS, N_STEPS = 3, 14          # 14 policy steps = 187 ms: 23 camera frames, 47 joint ticks per episode
slow = pytest.mark.skipif(not os.environ.get("TTJAX_SLOW_TESTS"), reason="long tier (TTJAX_SLOW_TESTS=1)")


def _controller(env):
    """A smooth joint-varying command (every joint moves, none near its limits in 0.2 s)."""
    freqs = jnp.linspace(1.0, 3.0, env.action_size)
    return (lambda s: None,
            lambda s, _: 0.3 * env.action_scale * jnp.sin(2 * jnp.pi * freqs * s.info["step"] * env.dt))


@pytest.fixture(scope="module")
def recorded():
    cfg = cellcfg.load(None, FAST_CELL)
    env = CellEnv(cfg, record=True)
    rec = recorders.record_episodes(env, _controller(env), N_ENVS, jax.random.PRNGKey(3), batch=N_ENVS, n_steps=N_STEPS)
    return cfg, env, rec


def test_cell_episode_runs_on_the_mjx_robot(recorded):
    cfg, env, rec = recorded
    assert env.robot is not None and env.n_substeps * env.sim_dt == pytest.approx(1 / 75)
    k = N_STEPS * env.n_substeps
    assert rec.q.shape == (N_ENVS, k, 8) and rec.ball_pos.shape == (N_ENVS, k, 3)
    assert np.all(np.isfinite(rec.q)) and np.all(np.isfinite(rec.ball_pos)) and not rec.fault.any()
    live = rec.alive[:, -1]
    assert live.any()
    # The joints follow the command (after the Table 4 action latency and the cell's own delay): they move.
    assert np.abs(rec.q[live, -1] - rec.q[live, 0]).max() > 0.01
    # The hidden values reach the MuJoCo model: kp is the MJCF's times the drawn scale.
    from ttjax.robot import load_mjmodel

    kp0 = load_mjmodel().actuator_gainprm[:, 0]
    np.testing.assert_allclose(env.robot.mjmodel.actuator_gainprm[:, 0], kp0 * env.hidden["kp_scale"], rtol=1e-6)
    assert np.all(env.robot.mjmodel.dof_frictionloss == env.hidden["frictionloss"])


def test_recorders_write_what_sysid_and_the_joint_reader_read(recorded, tmp_path):
    cfg, env, rec = recorded
    info = recorders.write_recordings(rec, cfg.recorder, tmp_path, seed=0)
    traj = load_csv(info["ball_csv"])
    assert traj.n_trajectories == info["ball_trajectories"] >= 1
    gaps = np.diff(traj.t_s, axis=1)[traj.valid[:, 1:]]
    assert np.median(gaps) == pytest.approx(1 / cfg.recorder.camera_hz, rel=1e-3)
    log = joint_log.read_joint_log(info["joints_csv"])
    assert log.n_episodes == N_ENVS and log.q.shape[-1] == len(JOINT_NAMES)
    np.testing.assert_allclose(np.diff(log.t_s[0][log.valid[0]]), cfg.recorder.joint_log_dt_s, atol=1e-7)
    every = cfg.log_every_steps
    n0 = int(log.valid[0].sum())
    np.testing.assert_array_equal(log.q[0, :n0].astype(np.float32), rec.q[0, ::every][:n0])
    np.testing.assert_array_equal(log.cmd[0, :n0].astype(np.float32), rec.cmd[0, ::every][:n0])
    # The controller holds a command for a whole control tick.
    assert np.array_equal(rec.cmd[0, every * 20], rec.cmd[0, every * 20 + every - 1])


def test_training_side_reads_recordings_only(recorded, tmp_path):
    """Other hidden values, the same recordings: the files (what sysid and the robot fit read) are
    byte-identical, and no training-side module imports the cell or reads its file."""
    cfg, env, rec = recorded
    other = cellcfg.load(None, FAST_CELL + ["seed=7", "robot.hidden.delay_ms=[5,6,7,8,9,10,11,12]"])
    assert not np.allclose(cellcfg.hidden_values(other)["kp_scale"], env.hidden["kp_scale"])
    a = recorders.write_recordings(rec, cfg.recorder, tmp_path / "a", seed=0)
    b = recorders.write_recordings(rec, other.recorder, tmp_path / "b", seed=0)
    for name in ("ball_csv", "joints_csv"):
        assert Path(a[name]).read_bytes() == Path(b[name]).read_bytes()
    ta, tb = load_csv(a["ball_csv"]), load_csv(b["ball_csv"])
    assert np.array_equal(ta.pos_m, tb.pos_m) and np.array_equal(ta.t_s, tb.t_s)
    training_side = [REPO / "envs", REPO / "ttjax" / "trainers", REPO / "ttjax" / "learners", REPO / "ttjax" / "sysid",
                     REPO / "ttjax" / "ball", REPO / "ttjax" / "robot"] + [REPO / "ttjax" / f for f in
                                                                           ("samplers.py", "latency.py", "policies.py")]
    for root in training_side:
        for f in ([root] if root.is_file() else root.rglob("*.py")):
            text = f.read_text()
            assert "ttjax.cell" not in text and "experiments/cells" not in text, f


@pytest.mark.parametrize("argv_of", [
    lambda cell, out: ["cell", "record", "--cell", cell, "--run", "zero", "--out", out],
    lambda cell, out: ["eval", str(REPO / "experiments/results/h200_bgs_warm_24700"), "--cell", cell, "--out", out],
])
def test_bad_cell_file_is_one_error_line(tmp_path, capsys, argv_of):
    bad = tmp_path / "cell.yaml"
    bad.write_text("seed: 0\nrobot:\n  hidden:\n    delay_ms: [5, 6, 7, 8, 9, 10, 11, 99]\n")
    out = tmp_path / "out"
    assert cli_main(argv_of(str(bad), str(out))) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robot.hidden.delay_ms" in err[0] and str(bad) in err[0], err
    assert not out.exists()
    with pytest.raises(InputError, match="robot.dt_s"):
        cellcfg.load(None, ["robot.dt_s=0.0015"])
    with pytest.raises(InputError, match="unknown key"):
        cellcfg.load(None, ["robot.gains=1"])


def test_hidden_values_are_drawn_reproducibly_inside_the_stated_ranges():
    a, b = cellcfg.load(None), cellcfg.load(None)
    va, vb = cellcfg.hidden_values(a), cellcfg.hidden_values(b)
    for name, (n, _, _) in cellcfg.HIDDEN.items():
        rng = np.asarray(getattr(a.robot.ranges, name))
        assert va[name].shape == (n,) and np.array_equal(va[name], vb[name])
        assert np.all((va[name] >= rng[:, 0]) & (va[name] <= rng[:, 1])), name
    fixed = cellcfg.hidden_values(cellcfg.load(None, ["robot.hidden.kp_scale=[1,1,1,1,1,1,1,1]"]))
    assert np.all(fixed["kp_scale"] == 1.0) and np.array_equal(fixed["delay_ms"], va["delay_ms"])


@slow
def test_default_cell_mjx_ball_episode_and_fault_counting():
    """The default cell (MuJoCo ball, spinning throws from the launch solve): episodes run, the ball
    flies and bounces by MuJoCo's contacts, and a blown-up robot is a counted fault that ends the episode."""
    env = CellEnv(cellcfg.load(None))
    assert env.ball.kind == "mjx" and env.throw_spin
    reset, step = jax.jit(jax.vmap(env.reset)), jax.jit(jax.vmap(env.step))
    s = reset(jax.random.split(jax.random.PRNGKey(0), 2))
    z = jnp.zeros((2, 8))
    for _ in range(40):
        s = step(s, z)
    assert np.all(np.isfinite(np.asarray(s.data.ball.pos)))
    bad = s.replace(done=jnp.zeros_like(s.done),
                    data=s.data.replace(robot=s.data.robot.replace(
                        mjx_data=s.data.robot.mjx_data.replace(qvel=s.data.robot.mjx_data.qvel.at[0, 3].set(1e5)))))
    s2 = step(bad, z)
    assert s2.metrics["physics_fault"][0] == 1 and s2.metrics["robot_fault"][0] == 1 and s2.done[0] == 1
    assert s2.metrics["physics_fault"][1] == 0
