"""The cell's recorders: episodes run in jit with every robot step's ball position and joint
command/position/velocity as arrays out of the rollout; the files are written outside jit.

(a) cameras: what a 125 Hz stereo rig reports of the ball (about 2 mm noise per axis, dropped
    frames, false detections at times of their own between frames), as `ttjax sysid`'s CSV
    (`traj_id,t,x,y,z`; loads with ttjax.sysid.io.load_csv);
(b) joints: the controller's log at its control tick (ttjax.robot.joint_log).
`record_episodes` runs N episodes with a controller (a run folder's policy, the scripted hitter or
a still robot) and writes both.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.robot import joint_log
from ttjax.sysid.io import MIN_POINTS_PER_TRAJECTORY


@dataclasses.dataclass(frozen=True)
class Recording:
    """N episodes of T policy steps x S robot steps = K robot steps each (numpy, host side).

    ball_pos: (N, K, 3) the ball at the end of robot step k, time (k + 1) dt_s from the throw (NaN after a
    contact that ended its flight, ball_mjx.MjxBallParams.stop_surfaces: no camera frame);
    q, qd, cmd: (N, K, 8) joints at the start of robot step k (time k dt_s) and the command the
    controller applied over it; alive: (N, K) the episode was running during step k;
    hit, returned, fault, valid: (N,) outcomes."""

    dt_s: float
    ball_pos: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    cmd: np.ndarray
    alive: np.ndarray
    hit: np.ndarray
    returned: np.ndarray
    fault: np.ndarray
    valid: np.ndarray


# ------------------------------------------------------------------ controllers
def zero_controller(env):
    return (lambda s: None, lambda s, ctx: jnp.zeros(env.action_size, jnp.float32))


def scripted_controller(env):
    """ttjax.scripted's hitter, planning with the training side's ball model at its own step (225 Hz):
    it knows the throw (privileged), not the cell."""
    import types

    from ttjax import scripted

    view = types.SimpleNamespace(ball_model=env.ball_model, ball_params=env.ball_params, sim_dt=1.0 / 225.0,
                                 limits=env.limits, q_home=env.q_home, latency_params=env.latency_params,
                                 config=env.config, dt=env.dt)
    return (lambda s: scripted.plan(view, s.info["throw"]), lambda s, p: scripted.action(view, s, p))


def policy_controller(env, run_dir):
    """The policy of a `ttjax train` rally run folder (observation normalisation and clip as trained)."""
    from ttjax import eval as ev
    from ttjax import policies
    from ttjax.trainers import rally

    cfg, theta, norm, _ = ev.load_run(run_dir)
    pol = policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size))
    flat = policies.flat(pol, jax.random.PRNGKey(0))
    scale = rally.action_scale(env)
    use_norm = cfg.learner.resolved().obs_norm
    clip = cfg.policy.obs_clip

    def act(s, _):
        x = norm.normalize(s.obs, clip) if use_norm else s.obs
        return flat.apply(theta, jnp.where(jnp.isfinite(x), x, 0.0), scale)

    return (lambda s: None, act)


def controller_of(env, spec: str):
    """'zero', 'scripted' or a run folder."""
    if spec == "zero":
        return zero_controller(env)
    if spec == "scripted":
        return scripted_controller(env)
    return policy_controller(env, spec)


# ------------------------------------------------------------------ the rollout
def make_rollout(env, controller, n_steps: int | None = None):
    """jit(vmap) keys (B, 2) -> dict of per-robot-step arrays (B, T * S, ...) and outcomes (B,).
    `env` must be a CellEnv built with record=True."""
    if not getattr(env, "record", False):
        raise ValueError("make_rollout needs a CellEnv(record=True)")
    plan, act = controller
    T = int(n_steps or env.cell_config.episode_steps)

    def one(key):
        s = env.reset(key)
        ctx = plan(s)

        def body(carry, _):
            s, hit, ret, fault = carry
            alive = s.done == 0
            nxt = env.step(s, act(s, ctx))
            m = nxt.metrics
            hit = hit | (alive & (m["hit"] > 0))
            ret = ret | (alive & (m["land_opponent"] > 0))
            fault = fault | (alive & (m["physics_fault"] > 0))
            return (nxt, hit, ret, fault), (nxt.info["record"], alive)

        f = jnp.zeros((), bool)
        (s_end, hit, ret, fault), (rec, alive) = jax.lax.scan(body, (s, f, f, f), None, length=T)
        flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in rec.items()}
        flat["alive"] = jnp.repeat(alive, env.n_substeps)
        return flat, {"hit": hit & ~fault, "returned": ret & ~fault, "fault": fault, "valid": s.info["throw"].valid}

    return jax.jit(jax.vmap(one))


def record_episodes(env, controller, n_episodes: int, key, batch: int = 64, n_steps: int | None = None) -> Recording:
    """N episodes in batches of `batch` (one compile), gathered to the host."""
    run = make_rollout(env, controller, n_steps)
    parts = []
    done = 0
    while done < n_episodes:
        key, k = jax.random.split(key)
        rec, out = jax.device_get(run(jax.random.split(k, batch)))
        take = min(batch, n_episodes - done)
        parts.append(({k: np.asarray(v)[:take] for k, v in rec.items()}, {k: np.asarray(v)[:take] for k, v in out.items()}))
        done += take
    cat = lambda name, i: np.concatenate([p[i][name] for p in parts])  # noqa: E731
    return Recording(dt_s=env.sim_dt, ball_pos=cat("ball_pos", 0), q=cat("q", 0), qd=cat("qd", 0), cmd=cat("cmd", 0),
                     alive=cat("alive", 0), hit=cat("hit", 1), returned=cat("returned", 1), fault=cat("fault", 1),
                     valid=cat("valid", 1))


# ------------------------------------------------------------------ (a) the cameras
def camera_detections(rec: Recording, rcfg, seed: int, first_id: int = 0):
    """What the rig reports: per episode (id, t (k,), pos (k, 3)) lists, time from the throw.

    Frames every 1 / camera_hz from t = 0 while the episode runs and the ball is inside the view
    box; each is dropped with `dropout_rate`, else reported with Gaussian `camera_noise_m` per axis.
    With `false_detection_rate` per frame a false detection comes at a time of its own between two
    frames (a reflection, a second blob): near the ball, 0.15 m std off. Episodes with fewer than
    ttjax.sysid's minimum detections are left out."""
    rng = np.random.default_rng(seed)
    n, k_steps, _ = rec.ball_pos.shape
    every = int(round(1.0 / (rcfg.camera_hz * rec.dt_s)))
    frame_dt = every * rec.dt_s
    # Ball track with its start: index 0 is the throw (t = 0), index k + 1 the end of robot step k.
    lo, hi = np.asarray(rcfg.view_lo_m), np.asarray(rcfg.view_hi_m)
    out = []
    for i in range(n):                                   # host side, once per recording
        alive = rec.alive[i]
        last = int(np.flatnonzero(alive)[-1]) + 1 if alive.any() else 0
        track = rec.ball_pos[i, :last]
        if last == 0:
            continue
        start = track[0] - (track[1] - track[0]) if last > 1 else track[0]
        track = np.concatenate([start[None], track])     # (last + 1, 3): at t = j dt
        t_track = np.arange(last + 1) * rec.dt_s
        idx = np.arange(0, last + 1, every)
        pos, t = track[idx], t_track[idx]
        seen = np.all((pos >= lo) & (pos <= hi), axis=1) & np.all(np.isfinite(pos), axis=1)
        keep = seen & (rng.random(len(idx)) >= rcfg.dropout_rate)
        det_t = t[keep]
        det_p = pos[keep] + rng.normal(0.0, rcfg.camera_noise_m, (int(keep.sum()), 3))
        false = seen & (rng.random(len(idx)) < rcfg.false_detection_rate)
        if false.any():
            ft = t[false] + rng.uniform(0.15, 0.85, int(false.sum())) * frame_dt
            fp = np.stack([np.interp(ft, t_track, track[:, a]) for a in range(3)], axis=1)
            fp = fp + rng.normal(0.0, 0.15, fp.shape)
            ok = np.all(np.isfinite(fp), axis=1)                 # not next to a frame with no ball
            ft, fp = ft[ok], fp[ok]
            det_t, det_p = np.concatenate([det_t, ft]), np.concatenate([det_p, fp])
            order = np.argsort(det_t, kind="stable")
            det_t, det_p = det_t[order], det_p[order]
        if len(det_t) >= MIN_POINTS_PER_TRAJECTORY:
            out.append((str(first_id + i), det_t, det_p))
    return out


def write_ball_csv(path, detections) -> Path:
    """`traj_id,t,x,y,z` (s, m), the format ttjax.sysid.io.load_csv reads."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w") as fh:
        fh.write("traj_id,t,x,y,z\n")
        for tid, t, p in detections:
            for ti, pi in zip(t, p):
                fh.write(f"{tid},{ti:.6f},{pi[0]:.5f},{pi[1]:.5f},{pi[2]:.5f}\n")
    return path


# ------------------------------------------------------------------ (b) the joint log
def joint_ticks(rec: Recording, rcfg, seed: int):
    """(t (N, L), cmd, q, qd (N, L, 8), valid (N, L)) at the controller's ticks while the episode runs:
    tick k every joint_log_dt_s from t = 0, q/qd measured then, cmd the command taken then."""
    every = int(round(rcfg.joint_log_dt_s / rec.dt_s))
    idx = np.arange(0, rec.q.shape[1], every)
    t = np.broadcast_to(idx * rec.dt_s, (rec.q.shape[0], len(idx)))
    q = rec.q[:, idx]
    if rcfg.joint_noise > 0:
        q = q + np.random.default_rng(seed + 1).normal(0.0, rcfg.joint_noise, q.shape)
    return t, rec.cmd[:, idx], q, rec.qd[:, idx], rec.alive[:, idx]


def write_recordings(rec: Recording, rcfg, out_dir, seed: int = 0, first_id: int = 0) -> dict:
    """ball.csv and joints.csv in out_dir; returns their paths and counts."""
    out_dir = Path(out_dir)
    det = camera_detections(rec, rcfg, seed, first_id)
    ball_path = write_ball_csv(out_dir / "ball.csv", det)
    t, cmd, q, qd, valid = joint_ticks(rec, rcfg, seed)
    keep = valid.any(axis=1)
    joints_path = joint_log.write_joint_log(out_dir / "joints.csv", t[keep], cmd[keep], q[keep], qd[keep], valid[keep],
                                            episode=[first_id + i for i in np.flatnonzero(keep)])
    return {"ball_csv": str(ball_path), "joints_csv": str(joints_path), "ball_trajectories": len(det),
            "ball_detections": int(sum(len(d[1]) for d in det)), "joint_episodes": int(keep.sum()),
            "joint_ticks": int(valid[keep].sum())}
