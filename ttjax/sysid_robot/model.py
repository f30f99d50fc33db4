"""The servo surrogate (ttjax.robot.servo's own step) simulated open-loop over windows, vectorized over
windows and joints; and its per-window squared errors.

Parameters per joint, theta (..., 8, 5) in PARAMS order: tau_s (s), delay_s (s), wn_radps (rad/s),
qd_max (m/s, rad/s), qdd_max (m/s^2, rad/s^2); `second` (8,) bool turns the second-order term on.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.robot.servo import ServoParams, second_order_transition, servo_step_2nd

PARAMS = ("tau_s", "delay_s", "wn_radps", "qd_max", "qdd_max")
TAU, DELAY, WN, VMAX, AMAX = range(5)


def servo_params(theta, second) -> ServoParams:
    """ServoParams of one theta (8, 5) (wn 0 where the second-order term is off)."""
    theta = jnp.asarray(theta)
    return ServoParams(tau_s=theta[..., TAU], delay_s=theta[..., DELAY], wn_radps=jnp.where(second, theta[..., WN], 0.0),
                       qd_max=theta[..., VMAX], qdd_max=theta[..., AMAX])


def delayed(cmd, delay_s, history: int, length: int, dt_s: float):
    """(N, W, 8) commands as the servo sees them at the window's ticks: the held signal of `cmd`
    (N, H + W, 8) shifted by delay_s (8,) and averaged over each tick (servo.delayed_commands'
    interpolation; differentiable in the delay)."""
    src = history + jnp.arange(length, dtype=jnp.float32)[:, None] - delay_s / dt_s          # (W, 8)
    i0 = jnp.clip(jnp.floor(src), 0, cmd.shape[1] - 2)          # the last tick: i0 = its previous, frac = 1
    frac = jnp.clip(src - i0, 0.0, 1.0)
    i0 = i0.astype(jnp.int32)
    take = lambda i: jnp.take_along_axis(cmd, jnp.broadcast_to(i[None], (cmd.shape[0],) + i.shape), axis=1)  # noqa: E731
    return (1.0 - frac) * take(i0) + frac * take(i0 + 1)


def simulate(theta, second, win: dict, limits, dt_s: float, history: int):
    """Open-loop run of the surrogate (servo.servo_step_2nd: first order on joints without the
    second-order term, the same arithmetic as servo_step) over every window from its measured
    initial state -> (q (N, W, 8), qd (N, W, 8)) after each tick."""
    params = servo_params(theta, second)
    length = win["q"].shape[1] - 1
    u = jnp.swapaxes(delayed(win["cmd"], params.delay_s, history, length, dt_s), 0, 1)
    on = params.wn_radps > 0
    transition = second_order_transition(params.tau_s, jnp.where(on, params.wn_radps, 1.0), dt_s)

    def step(carry, u_i):
        q, qd, qdd = carry
        q, qd, qdd = servo_step_2nd(params, limits, q, qd, qdd, u_i, dt_s, transition)
        return (q, qd, qdd), (q, qd)

    init = (win["q"][:, 0], win["qd"][:, 0], jnp.where(on, win["qdd0"], 0.0))
    _, (q, qd) = jax.lax.scan(step, init, u)
    return jnp.swapaxes(q, 0, 1), jnp.swapaxes(qd, 0, 1)


def position_time_s(length: int, dt_s: float) -> float:
    """The time that turns a position error into a velocity-like one in the objective: half a window
    (a constant velocity error grows to about this times it in position, on average over the window)."""
    return 0.5 * length * dt_s


def residuals(theta, second, win: dict, limits, dt_s: float, history: int):
    """(N, W, 2, 8): velocity error and position error / position_time_s, both m/s or rad/s."""
    q, qd = simulate(theta, second, win, limits, dt_s, history)
    t_q = position_time_s(win["q"].shape[1] - 1, dt_s)
    return jnp.stack([qd - win["qd"][:, 1:], (q - win["q"][:, 1:]) / t_q], axis=2)


def window_errors(theta, second, win: dict, limits, dt_s: float, history: int):
    """Per window and joint, each (N, 8): objective SSE, q SSE (m^2, rad^2), qd SSE ((m/s)^2, (rad/s)^2),
    summed over ticks; the simulation's largest |qd| and |qd change| / dt_s (m/s^2, rad/s^2); and the
    qd residual (N, W, 8), model - measured (for the plots)."""
    q, qd = simulate(theta, second, win, limits, dt_s, history)
    eq = jnp.sum((q - win["q"][:, 1:]) ** 2, axis=1)
    eqd = jnp.sum((qd - win["qd"][:, 1:]) ** 2, axis=1)
    t_q = position_time_s(win["q"].shape[1] - 1, dt_s)
    qd_all = jnp.concatenate([win["qd"][:, :1], qd], axis=1)
    return (eqd + eq / t_q ** 2, eq, eqd, jnp.max(jnp.abs(qd), axis=1),
            jnp.max(jnp.abs(jnp.diff(qd_all, axis=1)), axis=1) / dt_s, qd - win["qd"][:, 1:])


def as_arrays(windows) -> dict:
    """The jnp arrays of a sysid_robot.windows.Windows that the simulation reads."""
    return {k: jnp.asarray(getattr(windows, k)) for k in ("q", "qd", "qdd0", "cmd")}


def default_theta(tau_s, limits) -> np.ndarray:
    """theta (8, 5) of a first-order surrogate with no delay and the robot's limits."""
    n = len(limits.qd_max)
    return np.stack([np.broadcast_to(np.asarray(tau_s, np.float32), (n,)), np.zeros(n), np.full(n, 60.0),
                     np.asarray(limits.qd_max), np.asarray(limits.qdd_max)], axis=-1).astype(np.float32)
