"""`ttjax sysid-racket`: the paddle's restitution read from racket hits in a camera track and a joint log.

The synthetic set is made without ttjax.ball's impact model: the robot moves at a constant joint velocity
through the kinematic chain, the ball meets the blade at a chosen point, leaves with a chosen normal
restitution and tangential change, and flies with quadratic drag integrated finely (not the reader's
quadratic); a 125 Hz camera with 2 mm noise, dropped frames and false detections sees it."""

import json

import jax
import numpy as np
import pytest

from ttjax.ball.io import load_model
from ttjax.errors import InputError
from ttjax.robot.joint_log import write_joint_log
from ttjax.robot.limits import default_limits
from ttjax.robot.model import chain_paddle_pose, chain_paddle_velocity, home_q
from ttjax.sysid import racket

E_TRUE = 0.86
BALL_R = 0.02
KD = 0.14
G = np.array([0.0, 0.0, -9.81])


def _fly(x, v, duration, dt):
    """RK4 of x'' = g - Kd |v| v from (x, v) over `duration` (negative: backward); (times, positions)."""
    def acc(vv):
        return G - KD * np.linalg.norm(vv) * vv
    n = int(round(abs(duration) / abs(dt)))
    h = duration / n
    ts, xs = [0.0], [x.copy()]
    for k in range(n):
        k1x, k1v = v, acc(v)
        k2x, k2v = v + 0.5 * h * k1v, acc(v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, acc(v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, acc(v + h * k3v)
        x = x + h / 6 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
        ts.append((k + 1) * h)
        xs.append(x.copy())
    return np.array(ts), np.array(xs)


def _synthetic(tmp_path, n_hits=40, seed=0):
    lim = default_limits()
    chain = lim.chain
    pose = jax.jit(lambda q, qd: (chain_paddle_pose(chain, q), chain_paddle_velocity(chain, q, qd)))
    rng = np.random.default_rng(seed)
    q_home = np.asarray(home_q(), np.float64)
    t_hit = 0.3
    ticks = np.arange(0.0, 0.6, 0.004)
    rows, logs = [], []
    for i in range(n_hits + 2):
        q0 = q_home + rng.normal(0.0, 0.1, 8)
        qd = rng.normal(0.0, 0.6, 8)
        (c, rot), (v_p, w_p) = (tuple(np.asarray(a, np.float64) for a in pair) for pair in pose(
            np.float32(q0), np.float32(qd)))
        side = 1.0 if rng.random() < 0.5 else -1.0
        n = side * rot[:, 2]
        tang = np.linalg.svd(n[None])[2][1:]            # two unit vectors in the face's plane
        contact = c + (rng.uniform(-0.4, 0.4, 2) * float(lim.paddle_radius_m)) @ tang
        x_h = contact + BALL_R * n
        surface = v_p + np.cross(w_p, contact - c)
        u_t = rng.uniform(-2.0, 2.0, 2) @ tang
        approach = rng.uniform(3.0, 10.0)
        u_in = -approach * n + u_t
        u_out = E_TRUE * approach * n + 0.6 * u_t
        if i == n_hits:                                  # a ball that passes the blade's plane far off the disc
            x_h = c + 0.5 * tang[0] + 0.02 * n
            u_out = u_in
        t_b, x_b = _fly(x_h, u_in + surface, -0.1, 2.5e-4)
        t_f, x_f = _fly(x_h, u_out + surface, 0.1, 2.5e-4)
        frames = t_hit + rng.uniform(-0.004, 0.004) + np.arange(-11, 12) / 125.0
        pos = np.stack([np.where(frames < t_hit, np.interp(frames, t_hit + t_b[::-1], x_b[::-1, a]),
                                 np.interp(frames, t_hit + t_f, x_f[:, a])) for a in range(3)], axis=1)
        keep = rng.random(len(frames)) > 0.03
        pos = pos + rng.normal(0.0, 0.002, pos.shape)
        tid = str(100 + i)
        det = [(t, p) for t, p, k in zip(frames, pos, keep) if k]
        if rng.random() < 0.3:                            # a false detection between two frames
            det.append((frames[5] + 0.003, pos[5] + rng.normal(0.0, 0.15, 3)))
        rows += [(tid, t, p) for t, p in sorted(det, key=lambda d: d[0])]
        if i < n_hits + 1:                                # the last trajectory has no joint log
            q_t = q0 + np.outer(ticks - t_hit, qd)
            logs.append((tid, q_t, np.broadcast_to(qd, q_t.shape)))
    ball = tmp_path / "ball.csv"
    with open(ball, "w") as fh:
        fh.write("traj_id,t,x,y,z\n")
        for tid, t, p in rows:
            fh.write(f"{tid},{t:.6f},{p[0]:.5f},{p[1]:.5f},{p[2]:.5f}\n")
    joints = write_joint_log(tmp_path / "joints.csv", np.broadcast_to(ticks, (len(logs), len(ticks))),
                             np.stack([lg[2] for lg in logs]), np.stack([lg[1] for lg in logs]),
                             np.stack([lg[2] for lg in logs]), episode=[lg[0] for lg in logs])
    return ball, joints


@pytest.fixture(scope="module")
def report(tmp_path_factory):
    d = tmp_path_factory.mktemp("racket")
    ball, joints = _synthetic(d)
    return racket.identify(ball, joints, d / "out", log=lambda m: None), d


def test_the_paddle_restitution_is_read_from_the_hits(report):
    rep, d = report
    e = rep["paddle_restitution"]
    assert e["identified"] and e["used"] >= 34, e
    assert abs(e["value"] - E_TRUE) < 0.02, e
    assert e["ci95"][0] - 0.01 < E_TRUE < e["ci95"][1] + 0.01, e
    # Held out, the fitted value predicts the departure speed better than the training default (0.73).
    h = e["holdout_departure_rmse_mps"]
    assert h["fitted"] < 0.5 * h["prior"], h
    # The trajectory past the disc is no hit, the one without a joint log is counted too.
    assert rep["left_out"].get("no joint log for the trajectory") == 1, rep["left_out"]
    assert sum(rep["left_out"].values()) + e["hits"] == rep["trajectories"]
    model, params = load_model(d / "out" / "ball_model.json")
    assert float(params.paddle_restitution) == pytest.approx(e["value"], abs=1e-6)
    assert json.loads((d / "out" / "ball_model.json").read_text())["source"].startswith("ttjax sysid-racket")
    assert (d / "out" / "racket_hits.png").stat().st_size > 1000


def test_too_few_hits_keep_the_prior(report):
    _, d = report
    hits = racket.read_hits(*_inputs(d), float(default_limits().paddle_radius_m), BALL_R)[0]
    e = racket.fit_restitution(hits[:racket.MIN_HITS - 1], 0.73)
    assert not e["identified"] and e["value"] == 0.73


def _inputs(d):
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.sysid.io import read_detections

    return read_detections(d / "ball.csv")[0], read_joint_log(d / "joints.csv"), default_limits().chain


def test_a_missing_file_is_one_input_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        racket.check_files(tmp_path / "nope.csv", tmp_path / "joints.csv")
