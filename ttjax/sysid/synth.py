"""Recorded-looking trajectories from the project's own simulator (ttjax.ball): throws toward the
robot half, sampled like a stereo rig (noise, false detections, missing frames), optionally seen
through a wrong sensor frame. The tests hide an effect in these and ask the loop to find it."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import ball
from ttjax.sysid.io import Trajectories


@dataclasses.dataclass(frozen=True)
class Rig:
    rate_hz: float = 125.0
    duration_s: float = 0.64
    noise_m: float = 0.002
    outlier_fraction: float = 0.02
    outlier_size_m: float = 0.15
    missing_fraction: float = 0.05
    substeps: int = 4               # simulator steps per camera frame
    sensor_height_m: float = 0.0    # sensing error: data z = true z + this
    paddle: ball.Paddle | None = None   # a still surface in the room that the fit's model lacks


def board(y_m: float = -0.9, z_m: float = 0.25, radius_m: float = 0.6) -> ball.Paddle:
    """A still board across the robot end, facing along y (a paddle held in the way, a catch
    board): throws that reach it fly back, an impact the sysid model has no surface for."""
    rot = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])    # face normal along y
    return ball.Paddle.make((0.0, y_m, z_m), rot, radius_m=radius_m)


def throws(n: int, seed: int, spin_radps: float = 0.0) -> ball.BallState:
    """Throws from the opponent half that bounce on the robot half (world frame)."""
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(-0.3, 0.3, n), rng.uniform(1.0, 1.3, n), rng.uniform(0.3, 0.5, n)], 1)
    vel = np.stack([rng.uniform(-0.6, 0.6, n), rng.uniform(-5.0, -4.0, n), rng.uniform(0.5, 1.2, n)], 1)
    spin = np.zeros((n, 3))
    if spin_radps:
        spin[:, 0] = rng.choice([-1.0, 1.0], n) * rng.uniform(0.5, 1.0, n) * spin_radps
        spin[:, 2] = rng.uniform(-0.3, 0.3, n) * spin_radps
    return ball.BallState(pos=jnp.asarray(pos, jnp.float32), vel=jnp.asarray(vel, jnp.float32),
                          spin=jnp.asarray(spin, jnp.float32))


def serves(n: int, seed: int) -> ball.BallState:
    """Serves from behind the opponent end (world frame): they bounce on the server's half, clear
    the net and bounce on the robot half."""
    rng = np.random.default_rng(seed)
    pos = np.stack([rng.uniform(-0.3, 0.3, n), rng.uniform(1.35, 1.5, n), rng.uniform(0.25, 0.35, n)], 1)
    vel = np.stack([rng.uniform(-0.4, 0.4, n), rng.uniform(-4.6, -3.8, n), rng.uniform(-1.6, -1.0, n)], 1)
    return ball.BallState(pos=jnp.asarray(pos, jnp.float32), vel=jnp.asarray(vel, jnp.float32),
                          spin=jnp.zeros((n, 3), jnp.float32))


def record(model: ball.BallModel, params: ball.BallParams, state0: ball.BallState, rig: Rig,
           seed: int, source: str = "synthetic", truth: bool = False, normal_tilt_rad=None, bounce=None):
    """Simulate each throw with ttjax.ball and sample it the way a detector reports it. With
    `truth`, also the (N, L) flags of the false detections, aligned with the returned arrays.
    Bounces that do not repeat: `normal_tilt_rad` (N, 2), each throw's tilt of the table's contact normal
    (ball.TABLE_NORMAL_TILT); `bounce`, a dict of such per-throw values by their `params.extra` key
    (ball.TABLE_NORMAL_TILT (N, 2), ball.TABLE_RESTITUTION_KICK (N,), ball.TABLE_SPIN_KICK (N, 3); and of the
    flight, ball.DRAG_KD_OFFSET (N,))."""
    dt = 1.0 / (rig.rate_hz * rig.substeps)
    n_frames = int(round(rig.duration_s * rig.rate_hz))
    steps = n_frames * rig.substeps
    per_throw = dict(bounce or {})
    if normal_tilt_rad is not None:
        per_throw[ball.TABLE_NORMAL_TILT] = normal_tilt_rad
    per_throw = {k: jnp.asarray(v, jnp.float32) for k, v in per_throw.items()}

    def one(s, own):
        p = params.replace(extra={**params.extra, **own}) if own else params
        return ball.rollout(model, p, s, steps, dt, rig.paddle)

    states, _ = jax.vmap(one)(state0, per_throw)
    pos = np.asarray(states.pos[:, ::rig.substeps][:, :n_frames], np.float64)
    n = pos.shape[0]
    rng = np.random.default_rng(seed)
    t = np.arange(n_frames) / rig.rate_hz
    pos = pos + rng.normal(0.0, rig.noise_m, pos.shape)
    pos[..., 2] += rig.sensor_height_m
    false = rng.random((n, n_frames)) < rig.outlier_fraction
    pos[false] += rng.normal(0.0, rig.outlier_size_m, (false.sum(), 3))
    keep = rng.random((n, n_frames)) >= rig.missing_fraction
    keep[:, 0] = True                      # the first detection defines t = 0
    # CSV line of each kept point, as write_csv would number them (header on line 1)
    lines = 1 + np.cumsum(keep.ravel()).reshape(keep.shape)
    traj = Trajectories.pack(source, [str(i) for i in range(n)], [t[k] for k in keep], [pos[i, keep[i]] for i in range(n)],
                             [lines[i, keep[i]] for i in range(n)], np.zeros(n))
    if not truth:
        return traj
    flags = np.zeros(traj.valid.shape, bool)
    for i in range(n):
        flags[i, :keep[i].sum()] = false[i, keep[i]]
    return traj, flags


def write_csv(traj: Trajectories, path) -> None:
    rows = ["traj_id,t,x,y,z"]
    for i, tid in enumerate(traj.traj_id):
        for t, p in zip(traj.t_s[i][traj.valid[i]], traj.pos_m[i][traj.valid[i]]):
            rows.append(f"{tid},{t:.6f},{p[0]:.5f},{p[1]:.5f},{p[2]:.5f}")
    from pathlib import Path

    Path(path).write_text("\n".join(rows) + "\n")
