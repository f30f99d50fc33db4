"""The coupled fit as the model the rally env loads (servo_model.json format 2, ttjax.robot.servo.CoupledServoParams)
and scored as the env steps it (ttjax.robot.servo.coupled_servo_step: M(q) of the MJCF at the simulated pose
once per policy step's length, the command delayed on the command line's interpolation, then slewed), not through the fit's own simulation
(coupled.simulate: M at the window's first pose, slew before delay on 1 ms sub-steps).

Per joint: the delay the env draws around, the time constant of a first-order fit to the model's own step
response at the reference pose (ttjax.sysid_robot.steps, like with like against a robot's step), and the held-out
q RMSE on all windows (each window scored with its fold's fit) over the default surrogate's.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.robot.servo import CoupledServoParams, coupled_servo_step, coupled_slew
from ttjax.sysid_robot import model as M


def params_of(p: np.ndarray, const: dict, spread_s=None) -> CoupledServoParams:
    """CoupledServoParams of the coupled fit's p (8, 4) (coupled.PARAMS) with its constants (kp, c: the MJCF's;
    amax: the published acceleration limits; vmax: the speed clip) and a delay spread (8,) s (None: 0)."""
    p = np.asarray(p, np.float64)
    f32 = lambda a: jnp.asarray(np.asarray(a, np.float64), jnp.float32)  # noqa: E731
    return CoupledServoParams(kp=f32(const["kp"] * np.exp(p[:, 0])), c=f32(const["c"] * np.exp(p[:, 1])),
                              delay_s=f32(p[:, 2]), delay_spread_s=f32(np.zeros(8) if spread_s is None else spread_s),
                              slew_qdd_max=f32(const["amax"] * np.exp(p[:, 3])), qd_max=f32(const["vmax"]))


INERTIA_HOLD_S = 1.0 / 75.0   # the rally env takes M(q) once per policy step (75 Hz) and holds it over its substeps


@functools.partial(jax.jit, static_argnames=("dt_s", "history"))
def simulate(params: CoupledServoParams, limits, inertia, win: dict, dt_s: float, history: int):
    """Open loop over every window as the env steps the model -> (q (N, W, 8), qd (N, W, 8)) after each tick:
    the window's commands (N, H + W, 8) delayed per tick (servo.delayed_commands' arithmetic), the slew run over
    the history, then coupled_servo_step per tick from the measured q, qd, qdd at the window's first tick, M(q)^-1
    taken at the simulated pose every round(INERTIA_HOLD_S / dt_s) ticks and held between (3 ticks of 4 ms)."""
    from ttjax.robot.inertia import mass_matrix, spd_inverse

    length = win["q"].shape[1] - 1
    u = M.delayed(win["cmd"], params.delay_s, 0, history + length, dt_s)                  # (N, H + W, 8)
    every = max(1, round(INERTIA_HOLD_S / dt_s))

    def one(u_seq, q0, qd0, qdd0):
        def slew(s, ui):
            return coupled_slew(params, s, ui, dt_s)[1], None
        s0, _ = jax.lax.scan(slew, u_seq[0], u_seq[:history])

        def step(c, x):
            ui, k = x
            q, qd, qdd, s, minv = c
            minv = jnp.where(k % every == 0, spd_inverse(mass_matrix(limits.chain, inertia, q)), minv)
            q, qd, qdd, s = coupled_servo_step(params, limits, inertia, q, qd, qdd, s, ui, dt_s, minv=minv)
            return (q, qd, qdd, s, minv), (q, qd)
        c0 = (q0, qd0, qdd0, s0, jnp.zeros((8, 8), q0.dtype))
        return jax.lax.scan(step, c0, (u_seq[history:], jnp.arange(length)))[1]

    return jax.vmap(one)(u, win["q"][:, 0], win["qd"][:, 0], win["qdd0"])


def window_sse(params, limits, inertia, win: dict, dt_s: float, history: int) -> np.ndarray:
    """(N, 8) q SSE per window (m^2, rad^2) of the model, in chunks of windows (one compiled shape)."""
    n = win["q"].shape[0]
    chunk = 128
    out = np.zeros((n, win["q"].shape[2]))
    for a in range(0, n, chunk):
        idx = np.arange(a, a + chunk).clip(max=n - 1)
        sub = {k: v[idx] for k, v in win.items()}
        q, _ = simulate(params, limits, inertia, sub, dt_s=dt_s, history=history)
        e = np.asarray(jnp.sum((q - sub["q"][:, 1:]) ** 2, axis=1))
        out[a:a + chunk] = e[:min(chunk, n - a)]
    return out


def step_response(params: CoupledServoParams, limits, inertia, dt_s: float) -> dict:
    """The model's step response from rest at the reference pose (ttjax.sysid_robot.steps' commands) ->
    steps.step_time_constants' {joint: {"tau_s", "dead_s"}}."""
    from ttjax.robot import home_q
    from ttjax.robot.joint_log import JointLog
    from ttjax.sysid_robot import steps

    sc = steps.step_commands(limits, dt_s)
    n, length = sc.shape[:2]
    q0 = np.asarray(home_q(), np.float64)
    win = {"q": jnp.broadcast_to(jnp.asarray(q0, jnp.float32), (n, length + 1, 8)),
           "qd": jnp.zeros((n, length + 1, 8), jnp.float32), "qdd0": jnp.zeros((n, 8), jnp.float32),
           "cmd": jnp.asarray(np.concatenate([sc[:, :1] * 0, sc], axis=1), jnp.float32)}
    q, qd = simulate(params, limits, inertia, win, dt_s=dt_s, history=1)
    q = np.concatenate([np.broadcast_to(q0, (n, 1, 8)), np.asarray(q, np.float64)], axis=1)[:, :length]
    qd = np.concatenate([np.zeros((n, 1, 8)), np.asarray(qd, np.float64)], axis=1)[:, :length]
    log = JointLog(source="<loaded coupled model>", episode=tuple(map(str, range(n))),
                   t_s=np.broadcast_to(np.arange(length) * dt_s, (n, length)), cmd=sc.astype(np.float64), q=q, qd=qd,
                   valid=np.ones((n, length), bool), line=np.zeros((n, length), int))
    return steps.step_time_constants(log, limits, dt_s)


def figures(ctx, cfit: dict, const: dict, spread_s, default_q_rmse: np.ndarray) -> dict:
    """The loaded model's figures: {"params" CoupledServoParams, "step" {joint: tau_s, dead_s}, "holdout_q" (8,)
    RMSE on all windows (each window with its fold's fit, as the env steps it), "holdout_q_over_default" (8,)}."""
    from ttjax.robot.inertia import default_chain_inertia

    w, lim, inertia = ctx.windows, ctx.limits, default_chain_inertia()
    params = params_of(cfit["p"], const, spread_s)
    win = M.as_arrays(w)
    held = np.zeros((len(w.episode), 8))
    for f, p in enumerate(cfit["p_folds"]):
        mine = ctx.fold_of_window == f
        if mine.any():
            sub = {k: v[np.flatnonzero(mine)] for k, v in win.items()}
            held[mine] = window_sse(params_of(p, const), lim, inertia, sub, w.dt_s, w.history)
    rmse = np.sqrt(held.sum(0) / max(len(w.episode) * w.length, 1))
    return {"params": params, "step": step_response(params, lim, inertia, w.dt_s), "holdout_q": rmse,
            "holdout_q_over_default": rmse / np.maximum(default_q_rmse, 1e-30)}
