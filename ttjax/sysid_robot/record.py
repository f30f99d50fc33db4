"""Joint logs to fit and test on, in the joint-log format (ttjax.robot.joint_log.JointLog): from the
servo surrogate itself (pure JAX: the control and the default-tier tests) or from mjx.step (today's
`dynamics` mode, optionally with a known command-to-motion delay and a changed damping gain).

Commands are fit_servo's: smooth random sequences plus one step sequence per joint, made safe along
their ideal path by the safety layer. Tick convention: row i holds the state measured at t_i and the
command reaching the controller at t_i (held to t_{i+1}); the actuator sees it delay_s later.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.robot.joint_log import JointLog
from ttjax.robot.servo import ServoParams, delayed_commands, draw_delays_s, servo_step, servo_step_2nd

TICK_S = 0.004               # EGM's ~250 Hz control tick


STAIR_S = 0.1               # a stair's length (s): two stairs per 0.2 s window
STAIR_FRACTION = 0.25       # a stair's height as a fraction of the staircase's base speed


def staircase(t: np.ndarray, base: float) -> np.ndarray:
    """(T,) the staircase of extra_stair_fractions, as a fraction of the speed limit: base for the first half of
    the episode, -base for the second (the joint comes back), plus STAIR_FRACTION x base up, 0, down, 0 every
    STAIR_S: small sharp velocity steps while the joint moves (no dry-friction breakaway, the controller's slew
    limit spans a robot step or two, not a ramp)."""
    sign = np.where(t < 0.5 * (t[-1] + (t[1] - t[0])), 1.0, -1.0)
    stair = np.asarray([0.0, 1.0, 0.0, -1.0])[(np.floor(t / STAIR_S).astype(int)) % 4]
    return sign * base * (1.0 + STAIR_FRACTION * stair)


def commands(limits, q0, seed: int, n_random: int, duration_s: float, dt_s: float = TICK_S,
             safe: bool = True, extra_step_fractions=(), extra_stair_fractions=()) -> np.ndarray:
    """(n_random + 8 (1 + len(extra_step_fractions)), T, 8) joint-velocity commands:
    fit_servo.command_sequences (smooth random plus one step sequence per joint at 60 % of the speed
    limit, made safe by the safety layer), then, per fraction in extra_step_fractions, one more step
    sequence per joint at that fraction of its speed limit (single-joint excitation in more episodes, so
    a held-out test by episode has some per joint); per fraction in extra_stair_fractions, one staircase
    sequence per joint (`staircase`: small steps on top of that fraction of the speed limit). safe=False skips
    the safety layer
    (its compile costs seconds) and keeps to 10-15 % of the speed limits (extra step fractions as given:
    keep them as small): for surrogate logs only, where the joint stops
    the commands may reach are part of the model being fitted."""
    from ttjax.robot.commands import safe_sequence, smooth_random_commands
    from ttjax.robot.fit_servo import command_sequences

    n_steps = int(round(duration_s / dt_s))
    if safe:
        out = command_sequences(limits, jnp.asarray(q0), jax.random.PRNGKey(seed), n_random, n_steps, dt_s)
        if not len(extra_step_fractions) and not len(extra_stair_fractions):
            return out
        t = np.arange(n_steps) * dt_s
        square = np.where((t % 1.2) < 0.3, 1.0, np.where(((t - 0.6) % 1.2) < 0.3, -1.0, 0.0))
        n_j = out.shape[-1]
        shapes = [square * f for f in extra_step_fractions] + [staircase(t, f) for f in extra_stair_fractions]
        raw = np.concatenate([s[None, :, None] * np.asarray(limits.qd_max)[None, None, :]
                              * np.eye(n_j)[:, None, :] for s in shapes]).astype(np.float32)
        extra, _ = jax.jit(jax.vmap(lambda r: safe_sequence(limits, jnp.asarray(q0), r, dt_s)))(jnp.asarray(raw))
        return np.concatenate([out, np.asarray(extra)])
    keys = jax.random.split(jax.random.PRNGKey(seed), n_random)
    raw = np.asarray(jax.vmap(lambda k: smooth_random_commands(k, limits, n_steps, dt_s, speed_fraction=0.1))(keys))
    t = np.arange(n_steps) * dt_s
    square = np.where((t % 1.2) < 0.3, 1.0, np.where(((t - 0.6) % 1.2) < 0.3, -1.0, 0.0))
    n_j = raw.shape[-1]
    steps = [square[None, :, None] * f * np.asarray(limits.qd_max)[None, None, :] * np.eye(n_j)[:, None, :]
             for f in (0.15,) + tuple(extra_step_fractions)]
    return np.concatenate([raw] + steps).astype(np.float32)


def _as_log(source: str, cmds, q, qd, dt_s: float) -> JointLog:
    n, length = cmds.shape[:2]
    t = np.broadcast_to(np.arange(length) * dt_s, (n, length)).copy()
    line = 2 + np.arange(n * length).reshape(n, length)
    return JointLog(source=source, episode=tuple(str(i) for i in range(n)), t_s=t, cmd=np.asarray(cmds, np.float64),
                    q=np.asarray(q, np.float64), qd=np.asarray(qd, np.float64), valid=np.ones((n, length), bool),
                    line=line)


@functools.partial(jax.jit, static_argnames=("dt_s",))
def _surrogate_run(params: ServoParams, limits, q0, cmds, delays, dt_s: float):
    seen = delayed_commands(cmds, delays, dt_s)

    def run(seq):
        def step(c, u):
            q, qd, qdd = c
            if params.wn_radps is None:
                q2, qd2 = servo_step(params, limits, q, qd, u, dt_s)
                qdd2 = qdd
            else:
                q2, qd2, qdd2 = servo_step_2nd(params, limits, q, qd, qdd, u, dt_s)
            return (q2, qd2, qdd2), (q, qd)
        z = jnp.zeros_like(q0)
        return jax.lax.scan(step, (q0, z, z), seq)[1]

    return jax.vmap(run)(seen)


def surrogate_log(params: ServoParams, limits, cmds, q0, dt_s: float = TICK_S, seed: int = 0,
                  noise_qd: float = 0.0, source: str = "<surrogate>") -> JointLog:
    """Log of the servo surrogate driven by cmds (E, T, 8) from rest at q0; each episode draws its
    delays (draw_delays_s); optional white noise of std noise_qd x qd_max on qd (and noise_qd x
    qd_max x tick on q)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), cmds.shape[0])
    delays = jax.vmap(lambda k: draw_delays_s(k, params))(keys)
    q, qd = (np.asarray(a, np.float64) for a in _surrogate_run(params, limits, jnp.asarray(q0), jnp.asarray(cmds),
                                                               delays, dt_s=dt_s))
    if noise_qd > 0:
        rng = np.random.default_rng(seed)
        scale = noise_qd * np.asarray(limits.qd_max)
        qd = qd + scale * rng.standard_normal(qd.shape)
        q = q + scale * dt_s * rng.standard_normal(q.shape)
    return _as_log(source, cmds, q, qd, dt_s)


def dynamics_model(dt_s: float, n_substeps: int, kv_scale=1.0):
    """The MJCF as an mjx.Model at a physics step of dt_s / n_substeps, the actuators' velocity gain kv
    scaled by kv_scale (scalar or (8,): the time constant kv / kp scales with it)."""
    from ttjax.robot.model import load_mjmodel, load_mjx

    mj = load_mjmodel()
    mj.opt.timestep = dt_s / n_substeps
    mj.actuator_biasprm[:, 2] *= np.broadcast_to(np.asarray(kv_scale, np.float64), (mj.nu,))
    return load_mjx(mj)


@functools.partial(jax.jit, static_argnames=("n_substeps", "dt_s"))
def _dynamics_run(mjx_model, q0, cmds, delays_s, dt_s: float, n_substeps: int):
    from ttjax.robot.servo import dynamics_step, make_dynamics_data

    fine = jnp.repeat(cmds, n_substeps, axis=1)                                 # held at physics rate
    seen = delayed_commands(fine, delays_s, dt_s / n_substeps)
    seen = seen.reshape(cmds.shape[0], cmds.shape[1], n_substeps, cmds.shape[2])

    def run(seq):
        def tick(d, u_sub):
            q, qd = d.qpos, d.qvel

            def sub(dd, u):
                return dynamics_step(mjx_model, dd, u, 1), None
            d, _ = jax.lax.scan(sub, d, u_sub)
            return d, (q, qd)
        return jax.lax.scan(tick, make_dynamics_data(mjx_model, q0), seq)[1]

    return jax.vmap(run)(seen)


def _mujoco_run(q0, cmds, delays_s, dt_s: float, n_substeps: int, kv_scale):
    """The same as _dynamics_run in plain MuJoCo (the MJCF and step mjx.step runs; C speed on a CPU)."""
    import mujoco

    from ttjax.robot.model import load_mjmodel

    mj = load_mjmodel()
    mj.opt.timestep = dt_s / n_substeps
    mj.actuator_biasprm[:, 2] *= np.broadcast_to(np.asarray(kv_scale, np.float64), (mj.nu,))
    fine = np.repeat(np.asarray(cmds, np.float32), n_substeps, axis=1)
    seen = np.asarray(delayed_commands(jnp.asarray(fine), jnp.asarray(delays_s), dt_s / n_substeps))
    data = mujoco.MjData(mj)
    q, qd = np.zeros(cmds.shape), np.zeros(cmds.shape)
    for e in range(cmds.shape[0]):            # host loop: C steps, thousands of them
        mujoco.mj_resetData(mj, data)
        data.qpos[:], data.act[:] = q0, q0
        for i in range(cmds.shape[1]):
            q[e, i], qd[e, i] = data.qpos, data.qvel
            for k in range(n_substeps):
                data.ctrl[:] = seen[e, i * n_substeps + k]
                mujoco.mj_step(mj, data)
    return q, qd


def dynamics_log(cmds, q0, delay_s=0.0, kv_scale=1.0, dt_s: float = TICK_S, n_substeps: int = 2,
                 source: str = "<dynamics>", backend: str = "mjx") -> JointLog:
    """Log of the `dynamics` mode (mjx.step, n_substeps per tick) driven by cmds (E, T, 8) from rest at
    q0, with the commands acting delay_s (scalar, (8,) or (E, 8), s) later and kv scaled by kv_scale.
    backend "mujoco": the same MJCF and step in plain MuJoCo (as fit_servo does; ~100x faster on a CPU)."""
    delays = jnp.broadcast_to(jnp.asarray(delay_s, jnp.float32), (cmds.shape[0], cmds.shape[2]))
    if backend == "mujoco":
        q, qd = _mujoco_run(np.asarray(q0, np.float64), cmds, delays, dt_s, n_substeps, kv_scale)
    else:
        model = dynamics_model(dt_s, n_substeps, kv_scale)
        q, qd = _dynamics_run(model, jnp.asarray(q0), jnp.asarray(cmds, jnp.float32), delays, dt_s=dt_s,
                              n_substeps=n_substeps)
    q, qd = np.asarray(q, np.float64), np.asarray(qd, np.float64)
    if not (np.all(np.isfinite(q)) and np.all(np.isfinite(qd))):
        raise RuntimeError("dynamics mode diverged while recording a joint log")
    return _as_log(source, cmds, q, qd, dt_s)
