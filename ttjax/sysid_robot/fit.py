"""Fitting the surrogate's per-joint parameters to windows: a grid for the start (delay x time constant
x damping ratio), then Levenberg-Marquardt on the open-loop errors, all folds at once (vmap over their
window weights) and every joint at once (the joints are decoupled: one forward-mode pass per parameter
gives every joint's Jacobian column).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ttjax.sysid_robot import model as M
from ttjax.sysid_robot.windows import MAX_DELAY_S

TAU_GRID_S = np.geomspace(0.005, 0.2, 12)
DELAY_GRID_STEP_S = 0.003
ZETA_GRID = (0.5, 0.8, 1.2, 2.0)     # second-order starts: damping ratio, wn = 2 zeta / tau
NEARLY_FIRST_ORDER_ZETA = 4.0
GRID_WINDOWS = 96                    # windows the start grid runs on (spread over episodes)
GRID_CHUNK = 256                     # parameter sets per pass of the start grid
LM_ITERATIONS = 24
DELAY_UNIT_S = 0.01                  # the LM's delay coordinate is delay / this


def bounds(default_theta: np.ndarray, max_delay_s: float):
    """(lo, hi) (8, 5): tau 2 ms..0.5 s, delay 0..max_delay_s, wn 5..500 rad/s (float32 matrix
    exponential stays accurate to 1e-3 there), limits 5 %..300 % of the robot's."""
    lo, hi = np.empty_like(default_theta), np.empty_like(default_theta)
    lo[:, M.TAU], hi[:, M.TAU] = 0.002, 0.5
    lo[:, M.DELAY], hi[:, M.DELAY] = 0.0, max_delay_s
    lo[:, M.WN], hi[:, M.WN] = 5.0, 500.0
    for k in (M.VMAX, M.AMAX):
        lo[:, k], hi[:, k] = 0.05 * default_theta[:, k], 3.0 * default_theta[:, k]
    return lo, hi


def _to_u(theta):
    return jnp.stack([jnp.log(theta[..., M.TAU]), theta[..., M.DELAY] / DELAY_UNIT_S, jnp.log(theta[..., M.WN]),
                      jnp.log(theta[..., M.VMAX]), jnp.log(theta[..., M.AMAX])], axis=-1)


def _from_u(u):
    return jnp.stack([jnp.exp(u[..., 0]), u[..., 1] * DELAY_UNIT_S, jnp.exp(u[..., 2]), jnp.exp(u[..., 3]),
                      jnp.exp(u[..., 4])], axis=-1)


@functools.partial(jax.jit, static_argnames=("dt_s", "history"))
def grid_errors(thetas, second, win, limits, dt_s: float, history: int):
    """Objective SSE (G, N, 8) of parameter sets thetas (G, 8, 5) on windows win."""
    def one(theta):
        return M.window_errors(theta, second, win, limits, dt_s, history)[0]
    return jax.lax.map(one, thetas, batch_size=GRID_CHUNK)


def grid_size() -> int:
    """Parameter sets per grid pass: every grid is padded to this, so one compiled program serves all."""
    return len(TAU_GRID_S) * (int(round(MAX_DELAY_S / DELAY_GRID_STEP_S)) + 1) * len(ZETA_GRID) + 1


def pad_sets(thetas: np.ndarray) -> np.ndarray:
    """(G, 8, 5) -> (grid_size(), 8, 5) by repeating the last set (the argmin is unchanged)."""
    n = grid_size()
    if len(thetas) > n:
        raise ValueError(f"{len(thetas)} parameter sets, the grid holds {n}")
    return np.concatenate([thetas, np.repeat(thetas[-1:], n - len(thetas), axis=0)])


def grid_start(theta: np.ndarray, free: np.ndarray, second: np.ndarray, windows, limits, lo, hi) -> np.ndarray:
    """theta (8, 5) with each joint's free time constant, delay and (second-order) damping ratio set to
    the best of a grid on up to GRID_WINDOWS windows; other parameters as given."""
    # Grid only what is free somewhere: the time constant, the delay, the second order's damping ratio.
    delays = np.arange(0.0, hi[0, M.DELAY] + 1e-9, DELAY_GRID_STEP_S) if free[:, M.DELAY].any() else np.zeros(1)
    zetas = np.asarray(ZETA_GRID) if free[:, M.WN].any() else np.ones(1)
    tau, dly, zeta = (a.ravel() for a in np.meshgrid(TAU_GRID_S, delays, zetas, indexing="ij"))
    thetas = np.repeat(theta[None], len(tau), axis=0)
    thetas[:, :, M.TAU] = np.where(free[:, M.TAU], tau[:, None], theta[:, M.TAU])
    thetas[:, :, M.DELAY] = np.where(free[:, M.DELAY], dly[:, None], theta[:, M.DELAY])
    wn = np.clip(2 * zeta[:, None] / thetas[:, :, M.TAU], lo[:, M.WN], hi[:, M.WN])
    thetas[:, :, M.WN] = np.where(free[:, M.WN], wn, theta[:, M.WN])
    # The given parameters are a start too, with a newly freed second-order term nearly first order
    # (damping ratio NEARLY_FIRST_ORDER_ZETA): the nested model starts where the smaller one ended.
    given = theta.copy()
    given[:, M.WN] = np.where(free[:, M.WN], np.clip(2 * NEARLY_FIRST_ORDER_ZETA / theta[:, M.TAU], lo[:, M.WN],
                                                     hi[:, M.WN]), theta[:, M.WN])
    thetas = np.concatenate([given[None], thetas])
    sse = grid_sse(thetas, second, windows, limits, n_windows=GRID_WINDOWS).sum(axis=1)   # (G, 8)
    best = np.argmin(sse, axis=0)
    return thetas[best, np.arange(theta.shape[0])]


def grid_sse(thetas: np.ndarray, second: np.ndarray, windows, limits, n_windows: int | None = None) -> np.ndarray:
    """Objective SSE (G, N, 8) of parameter sets (G, 8, 5) on the windows (all, or n_windows spread over
    them), in passes of grid_size() sets x GRID_WINDOWS windows, so one compiled program serves every grid."""
    n_all = len(windows.episode)
    idx = np.arange(n_all) if n_windows is None or n_windows >= n_all else \
        np.unique(np.linspace(0, n_all - 1, n_windows).astype(int))
    n_sets, size = len(thetas), grid_size()
    out = np.zeros((n_sets, len(idx), thetas.shape[1]))
    for s0 in range(0, n_sets, size):
        sets = jnp.asarray(pad_sets(thetas[s0:s0 + size]))
        for w0 in range(0, len(idx), GRID_WINDOWS):
            chunk = idx[w0:w0 + GRID_WINDOWS]
            padded = np.concatenate([chunk, np.repeat(chunk[-1:], GRID_WINDOWS - len(chunk))])
            sse = grid_errors(sets, jnp.asarray(second), M.as_arrays(windows.subset(padded)), limits,
                              dt_s=windows.dt_s, history=windows.history)
            out[s0:s0 + size, w0:w0 + len(chunk)] = np.asarray(sse)[:min(size, n_sets - s0), :len(chunk)]
    return out


@functools.partial(jax.jit, static_argnames=("dt_s", "history", "n_iter"))
def levenberg_marquardt(theta0, free, second, weights, win, limits, lo, hi, dt_s: float, history: int,
                        n_iter: int = LM_ITERATIONS):
    """Per fold (theta0 (F, 8, 5), window weights (F, N) or per joint (F, N, 8)) and joint, the free parameters (free (8, 5))
    that minimise the weighted open-loop objective -> (theta (F, 8, 5), objective (F, 8)). One compiled
    program serves every term set (free and second are arrays, not static)."""
    u_lo, u_hi = _to_u(lo), _to_u(hi)
    n_p = theta0.shape[-1]

    def one(theta, w):
        # Window weights (N,) shared by the joints, or (N, 8) per joint (each joint's own windows).
        sw = jnp.sqrt(w)[:, None, None, None] if w.ndim == 1 else jnp.sqrt(w)[:, None, None, :]

        def res(u):
            return M.residuals(_from_u(u), second, win, limits, dt_s, history) * sw

        def cost(u):
            return jnp.sum(res(u) ** 2, axis=(0, 1, 2))

        basis = jnp.broadcast_to(jnp.eye(n_p)[:, None, :], (n_p,) + theta.shape)

        def it(carry, _):
            u, lam = carry
            r, jac = jax.vmap(lambda v: jax.jvp(res, (u,), (v,)), out_axes=(None, 0))(basis)
            c = jnp.sum(r ** 2, axis=(0, 1, 2))
            a = jnp.einsum("knwcj,lnwcj->jkl", jac, jac)
            g = jnp.einsum("knwcj,nwcj->jk", jac, r)
            both = free[:, :, None] & free[:, None, :]
            diag = jnp.diagonal(a, axis1=1, axis2=2)
            ridge = lam[:, None] * diag + 1e-6 * jnp.max(diag, axis=1, keepdims=True) + 1e-30
            a = jnp.where(both, a, 0.0) + jnp.eye(n_p) * jnp.where(free, ridge, 1.0)[:, :, None]
            step = -jnp.linalg.solve(a, jnp.where(free, g, 0.0)[..., None])[..., 0]
            u_new = jnp.clip(u + jnp.where(free, step, 0.0), u_lo, u_hi)
            better = cost(u_new) < c
            u = jnp.where(better[:, None], u_new, u)
            lam = jnp.where(better, lam * 0.3, lam * 10.0)
            return (u, jnp.clip(lam, 1e-7, 1e7)), None

        u0 = jnp.clip(_to_u(theta), u_lo, u_hi)
        (u, _), _ = jax.lax.scan(it, (u0, jnp.full(theta.shape[0], 1e-3)), None, length=n_iter)
        return _from_u(u), cost(u)

    return jax.vmap(one)(theta0, weights)


@functools.partial(jax.jit, static_argnames=("dt_s", "history"))
def fold_errors(thetas, second, win, limits, dt_s: float, history: int):
    """(objective, q, qd) SSE and the simulation's largest |qd| and |qd change| / dt_s, each (F, N, 8), of
    every fold's theta (F, 8, 5) on every window."""
    return jax.vmap(lambda th: M.window_errors(th, second, win, limits, dt_s, history))(thetas)
