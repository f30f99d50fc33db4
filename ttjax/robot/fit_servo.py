"""Fit the `servo` mode's per-joint time constants to the `dynamics` mode and write
ttjax/data/servo_params.json:  python -m ttjax.robot.fit_servo [--out FILE] [--seed N].

Dynamics responses come from plain MuJoCo (the same MJCF and step as `mjx.step`, faster
on CPU for a few thousand steps); the servo is per-joint decoupled, so each joint's tau is
a 1-D grid search minimising the squared position error over all sequences.
"""

from __future__ import annotations

import argparse
import datetime
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.robot.commands import safe_sequence, smooth_random_commands
from ttjax.robot.limits import JOINT_NAMES, read_limits_file
from ttjax.robot.servo import SERVO_PARAMS_PATH, ServoParams, servo_step

TAU_GRID_S = np.geomspace(0.004, 0.3, 160)


def policy_timing():
    lim = read_limits_file()
    return 1.0 / lim["policy_rate_hz"], int(lim["substeps_per_policy_step"])


def command_sequences(limits, q0, key, n_random: int, n_steps: int, dt_s: float):
    """Smooth random sequences (all joints at once) plus one step sequence per joint
    (+-60 % of qd_max held 0.3 s, turned into acceleration-limited ramps by the safety
    layer), all made safe along their ideal path."""
    keys = jax.random.split(key, n_random)
    raw = jax.vmap(lambda k: smooth_random_commands(k, limits, n_steps, dt_s))(keys)
    t = np.arange(n_steps) * dt_s
    square = np.where((t % 1.2) < 0.3, 1.0, np.where(((t - 0.6) % 1.2) < 0.3, -1.0, 0.0))
    n_j = len(JOINT_NAMES)
    steps = square[None, :, None] * 0.6 * np.asarray(limits.qd_max)[None, None, :] * np.eye(n_j)[:, None, :]
    raw = jnp.concatenate([raw, jnp.asarray(steps, jnp.float32)], axis=0)
    cmds, _ = jax.jit(jax.vmap(lambda r: safe_sequence(limits, q0, r, dt_s)))(raw)
    return np.asarray(cmds)


def simulate_dynamics(mjmodel, q0, cmds, n_substeps: int):
    """Plain-MuJoCo `dynamics` mode: (n_seq, n_steps, 8) joint positions and velocities after
    each policy step."""
    import mujoco

    data = mujoco.MjData(mjmodel)
    qs, qds = np.zeros(cmds.shape), np.zeros(cmds.shape)
    for s in range(cmds.shape[0]):
        mujoco.mj_resetData(mjmodel, data)
        data.qpos[:], data.act[:] = q0, q0
        for i in range(cmds.shape[1]):
            data.ctrl[:] = cmds[s, i]
            for _ in range(n_substeps):
                mujoco.mj_step(mjmodel, data)
            qs[s, i], qds[s, i] = data.qpos, data.qvel
    if not np.all(np.isfinite(qs)):
        raise RuntimeError("dynamics mode diverged while recording fit data")
    return qs, qds


def simulate_servo(params, limits, q0, cmds, dt_s: float):
    """`servo` mode over (n_seq, n_steps, 8) commands -> positions after each step."""
    def run(seq):
        def step(carry, cmd):
            q, qd = servo_step(params, limits, carry[0], carry[1], cmd, dt_s)
            return (q, qd), q
        return jax.lax.scan(step, (q0, jnp.zeros_like(q0)), seq)[1]
    return jax.vmap(run)(cmds)


def fit(seed: int = 0, n_random: int = 24, duration_s: float = 2.4):
    from ttjax.robot.limits import default_limits
    from ttjax.robot.model import chain_paddle_pose, home_q, load_mjmodel

    limits = default_limits()
    dt_s, n_sub = policy_timing()
    n_steps = int(round(duration_s / dt_s))
    q0 = home_q()
    mjmodel = load_mjmodel()
    fit_cmds = command_sequences(limits, q0, jax.random.PRNGKey(seed), n_random, n_steps, dt_s)
    val_cmds = command_sequences(limits, q0, jax.random.PRNGKey(seed + 1000), n_random, n_steps, dt_s)
    q_dyn, _ = simulate_dynamics(mjmodel, np.asarray(q0), fit_cmds, n_sub)

    sweep = jax.jit(jax.vmap(lambda tau: simulate_servo(ServoParams(tau_s=jnp.full(8, tau)), limits, q0,
                                                        jnp.asarray(fit_cmds), dt_s)))
    q_servo = np.asarray(sweep(jnp.asarray(TAU_GRID_S, jnp.float32)))      # (grid, seq, step, 8)
    mse = np.mean((q_servo - q_dyn[None]) ** 2, axis=(1, 2))               # (grid, 8)
    best = np.argmin(mse, axis=0)
    tau = TAU_GRID_S[best]
    params = ServoParams(tau_s=jnp.asarray(tau, jnp.float32))

    # Held-out check: paddle distance between the two modes on fresh sequences.
    qv_dyn, _ = simulate_dynamics(mjmodel, np.asarray(q0), val_cmds, n_sub)
    qv_servo = np.asarray(jax.jit(lambda c: simulate_servo(params, limits, q0, c, dt_s))(jnp.asarray(val_cmds)))
    paddle = jax.jit(jax.vmap(jax.vmap(lambda q: chain_paddle_pose(limits.chain, q)[0])))
    dist = np.linalg.norm(np.asarray(paddle(jnp.asarray(qv_servo, jnp.float32))) -
                          np.asarray(paddle(jnp.asarray(qv_dyn, jnp.float32))), axis=-1)
    rms_joint = np.sqrt(np.mean((qv_servo - qv_dyn) ** 2, axis=(0, 1)))
    return {
        "tau_s": {n: float(t) for n, t in zip(JOINT_NAMES, tau)},
        "how": ("ttjax.robot.fit_servo: per-joint grid search over tau in "
                f"[{TAU_GRID_S[0]}, {TAU_GRID_S[-1]}] s ({len(TAU_GRID_S)} log-spaced values) minimising the "
                "squared joint-position error of servo_step vs the dynamics mode (plain MuJoCo, "
                f"assets/scene.xml, {n_sub} substeps per {dt_s:.5f} s policy step) over {n_random} smooth random "
                f"+ {len(JOINT_NAMES)} single-joint step command sequences of {duration_s} s from home_q, made safe by safety_layer; "
                f"seed {seed}"),
        "validation": {
            "sequences": int(val_cmds.shape[0]), "duration_s": duration_s, "seed": seed + 1000,
            "paddle_distance_m": {"median": float(np.median(dist)), "p95": float(np.percentile(dist, 95)),
                                  "max": float(dist.max())},
            "joint_rms_error": {n: float(e) for n, e in zip(JOINT_NAMES, rms_joint)},
        },
        "made": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }


def main(argv=None) -> int:
    from ttjax.runs import write_json

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=SERVO_PARAMS_PATH)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    result = fit(args.seed)
    write_json(args.out, result)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
