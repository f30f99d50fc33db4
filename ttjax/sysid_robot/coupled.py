"""The chain's coupling in the identification: a linear model of all 8 joints at each window's start pose,
the actuators' command slew, and the velocity sample's half servo step (`ttjax sysid-robot --coupled`).

Why (docs/sysid_robot.md, "Why a per-joint fit misreads the cell's delay"): on the cell the joints are the
MJCF's intvelocity PD servos, M(q) q'' = Kp (a - q) - C q' with a' = u the delayed command (C = kv + the
joint's damping), so in velocity form

    v'' = M(q)^-1 (Kp (u - v) - C v'),        v = q'.

A per-joint second order (the surrogate's qd''/wn^2 + tau qd' + qd = u) is that row with M diagonal; where
M(q) is not (j2 at home: M_jj 0.77 kg m^2 against 1 / (M^-1)_jj 0.41) a step of one joint moves the others
and the joint's own response is not second order, and a per-joint fit reads its delay short (j2 -1.8 ms,
-13 %, on the cell's ideal step). The cell's controller slews the delayed command to its acceleration limit
before the actuator (a ramp reads as delay: +0.5-1.4 ms on the cell's 2 % step), where the surrogate clips its
own acceleration; and MuJoCo's semi-implicit Euler makes the logged qd the position step over the last
servo step / its length, i.e. the velocity half a servo step earlier (qd - (h/2) qd').

Here, per joint: kp = kp_mjcf exp(p0), C = kv_mjcf exp(p1), delay p2 (s), the command slew limit
qdd_max exp(p3); M(q) the MJCF's joint-space inertia (armature included) at the window's first measured
pose (the arm's inertia is what the robot model knows; the gains, damping, delay and slew are what the log
must tell). Exact for a held input on sub-steps of tick / N_SUB (matrix exponential per window): the
delayed command on the sub-steps (the surrogate's linear interpolation), slew-limited, clipped to the speed
limit, drives x = (q, v, v'). Fitted (a grid start, the delay profiled with the gains refitted, then least
squares: scipy's trust region, the Jacobian by JAX forward mode; see identify_coupled) on the single-joint windows (ttjax.sysid_robot.single.own_windows: joint j's residual on j's own
windows; the chain's coupling needs every joint's gains at once, so all 32 parameters in one fit), the same
objective as the selection (qd error^2 + (q error / 0.1 s)^2), 4-fold by episode for the held-out errors.
The model servo_model.json format 2 carries (ttjax.sysid_robot.loaded: the rally env steps it with
ttjax.robot.servo.coupled_servo_step); the fit's own figures are report.json's `coupled`.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

N_SUB = 4                    # sub-steps per tick (1 ms at the 4 ms tick): the slew's and the delay's grid
PARAMS = ("log_kp_scale", "log_c_scale", "delay_s", "log_slew_scale")
LOG_GAIN_BOUND = float(np.log(3.0))
SLEW_BOUNDS = (float(np.log(0.5)), float(np.log(20.0)))
MAX_NFEV = 40
GRID_DELAY_S = np.arange(-6e-3, 6e-3 + 1e-9, 1.5e-3)
GRID_KP = (0.5, 0.7, 1.0, 1.4, 2.0)
GRID_C = (0.7, 1.0, 1.4)
PROFILE_DELAY_S = np.arange(-4e-3, 4e-3 + 1e-9, 1e-3)
PROFILE_NFEV = 15
REFINE_DELAY_S = np.arange(-1.5e-3, 1.5e-3 + 1e-9, 0.5e-3)
REFINE_NFEV = 20
FOLD_NFEV = 12
TAYLOR_TERMS = 12


def nominal_gains():
    """(kp (8,), kv (8,)) of the MJCF's actuators (its dof_damping is 0)."""
    from ttjax.robot.model import load_mjmodel

    mj = load_mjmodel()
    dof = mj.actuator_trnid[:, 0]
    return (np.asarray(mj.actuator_gainprm[:, 0], np.float64),
            np.asarray(-mj.actuator_biasprm[:, 2] + mj.dof_damping[dof], np.float64))


def inverse_mass_matrices(q: np.ndarray) -> np.ndarray:
    """(N, 8, 8) M(q)^-1 of the MJCF (armature included) at each pose q (N, 8), plain MuJoCo."""
    import mujoco

    from ttjax.robot.model import load_mjmodel

    mj = load_mjmodel()
    d = mujoco.MjData(mj)
    out = np.zeros((len(q), mj.nv, mj.nv))
    m = np.zeros((mj.nv, mj.nv))
    for n, qn in enumerate(np.asarray(q, np.float64)):
        d.qpos[:] = qn
        mujoco.mj_forward(mj, d)
        mujoco.mj_fullM(mj, d, m)
        out[n] = np.linalg.inv(m)
    return out


def transitions(kp, c, minv, dt_s: float):
    """(Phi (N, 24, 24), Gamma (N, 24, 8)) of x = (q, v, v') over dt_s for a held u, each window's M^-1: the
    matrix exponential's series to TAYLOR_TERMS (|A dt_s| <= ~0.6 at a millisecond within the gains' bounds,
    so the remainder is under 1e-9; ~10x cheaper than Pade with scaling and squaring under forward mode)."""
    n, nj = minv.shape[0], minv.shape[1]
    z = jnp.zeros((n, nj, nj), minv.dtype)
    eye = jnp.broadcast_to(jnp.eye(nj, dtype=minv.dtype), (n, nj, nj))
    mk, mc = minv * kp[None, None, :], minv * c[None, None, :]
    a = jnp.concatenate([jnp.concatenate([z, eye, z], 2), jnp.concatenate([z, z, eye], 2),
                         jnp.concatenate([z, -mk, -mc], 2)], 1) * dt_s
    b = jnp.concatenate([z, z, mk], 1) * dt_s
    # Phi = sum_k a^k / k!, Gamma = sum_k a^k / (k + 1)! b: by Horner from the highest term.
    eye3 = jnp.broadcast_to(jnp.eye(3 * nj, dtype=minv.dtype), (n, 3 * nj, 3 * nj))
    phi = eye3
    psi = eye3
    for k in range(TAYLOR_TERMS, 0, -1):
        phi = eye3 + jnp.einsum("nij,njk->nik", a, phi) / k
        psi = eye3 + jnp.einsum("nij,njk->nik", a, psi) / (k + 1)
    return phi, jnp.einsum("nij,njk->nik", psi, b)


def simulate(p, minv, win: dict, const: dict, dt_s: float, history: int, servo_dt_s: float = 0.0):
    """Open loop over every window from its measured state -> (q (N, W, 8), qd (N, W, 8)) at its ticks
    (qd as the log samples it: the velocity servo_dt_s / 2 earlier)."""
    kp = const["kp"] * jnp.exp(p[:, 0])
    c = const["c"] * jnp.exp(p[:, 1])
    amax = const["amax"] * jnp.exp(p[:, 3])
    dts = dt_s / N_SUB
    phi, gam = transitions(kp, c, minv, dts)
    fine = jnp.swapaxes(jnp.repeat(win["cmd"], N_SUB, axis=1), 0, 1)                      # ((H + W) S, N, 8)

    # The slew before the delay (they commute: both time-invariant; the cell delays first), so that the delay
    # acts by interpolation on the slewed signal and its derivative is the ramp's slope (delaying first, the
    # derivative through a binding clip is that of the ramp's first sub-step alone: least squares then does
    # not move the delay).
    def slew(s, ui):
        s = jnp.clip(s + jnp.clip(ui - s, -amax * dts, amax * dts), -const["vmax"], const["vmax"])
        return s, s
    _, slewed = jax.lax.scan(slew, fine[0], fine)
    slewed = jnp.swapaxes(slewed, 0, 1)                                                         # (N, n_tot, 8)
    n_tot = slewed.shape[1]
    src = jnp.arange(n_tot, dtype=jnp.float32)[:, None] - p[:, 2] / dts
    i0 = jnp.clip(jnp.floor(src), 0, n_tot - 2)
    frac = jnp.clip(src - i0, 0.0, 1.0)
    i0 = i0.astype(jnp.int32)
    take = lambda i: jnp.take_along_axis(slewed, jnp.broadcast_to(i[None], slewed.shape), axis=1)  # noqa: E731
    us = jnp.swapaxes((1.0 - frac) * take(i0) + frac * take(i0 + 1), 0, 1)[history * N_SUB:]
    x0 = jnp.concatenate([win["q"][:, 0], win["qd"][:, 0], win["qdd0"]], axis=1)

    def step(x, ui):
        x = jnp.einsum("nij,nj->ni", phi, x) + jnp.einsum("nij,nj->ni", gam, ui)
        return x, x
    _, xs = jax.lax.scan(step, x0, us)
    xs = jnp.swapaxes(xs[N_SUB - 1::N_SUB], 0, 1)                                           # (N, W, 24)
    nj = minv.shape[1]
    return xs[..., :nj], xs[..., nj:2 * nj] - 0.5 * servo_dt_s * xs[..., 2 * nj:]


@functools.partial(jax.jit, static_argnames=("dt_s", "history", "servo_dt_s"))
def _own_residuals(p, minv, win, const, joint, weight, dt_s: float, history: int, servo_dt_s: float):
    """(N, W, 2) of each window's own joint (joint (N,)): qd error, q error / the position time."""
    from ttjax.sysid_robot.model import position_time_s

    q, qd = simulate(p, minv, win, const, dt_s, history, servo_dt_s)
    pick = lambda a: jnp.take_along_axis(a, joint[:, None, None], axis=2)[..., 0]  # noqa: E731
    t_q = position_time_s(win["q"].shape[1] - 1, dt_s)
    r = jnp.stack([pick(qd) - pick(win["qd"][:, 1:]), (pick(q) - pick(win["q"][:, 1:])) / t_q], axis=2)
    return r * jnp.sqrt(weight)[:, None, None]


_own_jacobian = jax.jit(jax.jacfwd(_own_residuals), static_argnames=("dt_s", "history", "servo_dt_s"))


@functools.partial(jax.jit, static_argnames=("dt_s", "history", "servo_dt_s"))
def _window_sse(p, minv, win, const, dt_s: float, history: int, servo_dt_s: float):
    """Per window and joint (N, 8): q SSE, qd SSE, objective SSE."""
    from ttjax.sysid_robot.model import position_time_s

    q, qd = simulate(p, minv, win, const, dt_s, history, servo_dt_s)
    eq = jnp.sum((q - win["q"][:, 1:]) ** 2, axis=1)
    eqd = jnp.sum((qd - win["qd"][:, 1:]) ** 2, axis=1)
    return eq, eqd, eqd + eq / position_time_s(win["q"].shape[1] - 1, dt_s) ** 2


def start_of(theta_final: np.ndarray, single: dict | None, m_rows: np.ndarray, joint_rows: np.ndarray, kp0, c0):
    """The fit's start p (8, 4): where the single-joint stage fitted a second order (single["second_order"]: tau,
    wn, delay on the joint's own windows), kp = wn^2 M_jj (the mean over its own windows' poses), C = tau kp,
    its delay; elsewhere the MJCF's gains and the selection's delay. The slew at the published limit."""
    from ttjax.sysid_robot import model as M

    p = np.zeros((8, 4))
    p[:, 2] = theta_final[:, M.DELAY]
    so = None if single is None else single.get("second_order")
    tested = np.zeros(8, bool) if so is None else np.asarray(single["tested"], bool)
    for j in np.flatnonzero(tested):
        mine = joint_rows == j
        if not mine.any():
            continue
        m_eff = float(np.mean(m_rows[mine, j, j]))
        kp = so[j, M.WN] ** 2 * m_eff
        p[j, 0] = np.clip(np.log(kp / kp0[j]), -LOG_GAIN_BOUND + 1e-3, LOG_GAIN_BOUND - 1e-3)
        p[j, 1] = np.clip(np.log(so[j, M.TAU] * kp / c0[j]), -LOG_GAIN_BOUND + 1e-3, LOG_GAIN_BOUND - 1e-3)
        p[j, 2] = so[j, M.DELAY]
    return p


def _keep_better(best, best_p, p, win, minv, arrays, own_rows, dt_s, history, servo_dt_s):
    """Per joint: p's row where its own-window objective beats `best` (updated in place on best_p)."""
    obj = np.asarray(_window_sse(jnp.asarray(p, jnp.float32), minv, win, arrays, dt_s=dt_s, history=history,
                                 servo_dt_s=servo_dt_s)[2])
    sse = (obj * own_rows).sum(0)
    better = sse < best
    best_p[better] = p[better]
    return np.where(better, sse, best)


def grid_start(p0: np.ndarray, win, minv, arrays: dict, own_rows: np.ndarray, dt_s: float, history: int,
               servo_dt_s: float = 0.0) -> np.ndarray:
    """Per joint the best of a grid around p0 (delay offsets GRID_DELAY_S x kp factors GRID_KP x C factors
    GRID_C, every joint on the same grid point at once; each joint's own-window objective, which its own
    parameters dominate) -> p (8, 4). The objective has more than one valley along the delay against the
    gains: on the cell's logs least squares from the single-joint second order's values alone ended on
    gantry_y at +58 % (cost 2.7x that of the fit started at the truth), from the MJCF's gains and the
    selection's delays at +33 %."""
    best, best_p = np.full(p0.shape[0], np.inf), p0.copy()
    for dd in GRID_DELAY_S:
        for fk in GRID_KP:
            for fc in GRID_C:
                p = p0.copy()
                p[:, 0] = np.clip(p0[:, 0] + np.log(fk), -LOG_GAIN_BOUND, LOG_GAIN_BOUND)
                p[:, 1] = np.clip(p0[:, 1] + np.log(fc), -LOG_GAIN_BOUND, LOG_GAIN_BOUND)
                p[:, 2] = np.maximum(p0[:, 2] + dd, 0.0)
                best = _keep_better(best, best_p, p, win, minv, arrays, own_rows, dt_s, history, servo_dt_s)
    return best_p


def profile_start(p0: np.ndarray, win, minv, const: dict, joint, weight, own_rows: np.ndarray, dt_s: float,
                  history: int, servo_dt_s: float = 0.0, offsets=None) -> np.ndarray:
    """The delay profiled: at each offset of `offsets` (PROFILE_DELAY_S) (all joints' delays moved together) the gains and
    slew fitted with the delays held (PROFILE_NFEV evaluations), then per joint the offset with the lowest own-window
    objective -> p (8, 4). Ramps (the slew-limited steps) tell the delay plus the lag C / kp better than either:
    the objective's valley runs along that sum, and least squares started on one side of it stays there."""
    arrays = {k: jnp.asarray(v) for k, v in const.items() if k != "max_delay_s"}
    free = np.ones((8, 4), bool)
    free[:, 2] = False
    best, best_p = np.full(p0.shape[0], np.inf), p0.copy()
    for dd in PROFILE_DELAY_S if offsets is None else offsets:
        p = p0.copy()
        p[:, 2] = np.clip(p0[:, 2] + dd, 0.0, const["max_delay_s"])
        p = fit(win, minv, const, joint, weight, dt_s, history, p, free, servo_dt_s, max_nfev=PROFILE_NFEV)
        best = _keep_better(best, best_p, p, win, minv, arrays, own_rows, dt_s, history, servo_dt_s)
    return best_p


def fit(win, minv, const, joint, weight, dt_s: float, history: int, start: np.ndarray, free: np.ndarray,
        servo_dt_s: float = 0.0, max_nfev: int | None = None) -> np.ndarray:
    """Least squares of the free parameters (8, 4) bool from start (8, 4) -> p (8, 4)."""
    from scipy.optimize import least_squares

    args = dict(dt_s=dt_s, history=history, servo_dt_s=servo_dt_s)
    idx = np.flatnonzero(free.ravel())
    lo = np.tile([-LOG_GAIN_BOUND, -LOG_GAIN_BOUND, 0.0, SLEW_BOUNDS[0]], (8, 1)).ravel()[idx]
    hi = np.tile([LOG_GAIN_BOUND, LOG_GAIN_BOUND, const["max_delay_s"], SLEW_BOUNDS[1]], (8, 1)).ravel()[idx]
    base = np.asarray(start, np.float64).ravel()
    arrays = {k: jnp.asarray(v) for k, v in const.items() if k != "max_delay_s"}

    def full(x):
        p = base.copy()
        p[idx] = x
        return jnp.asarray(p.reshape(8, 4), jnp.float32)

    def fun(x):
        return np.asarray(_own_residuals(full(x), minv, win, arrays, joint, weight, **args), np.float64).ravel()

    def jac(x):
        j = np.asarray(_own_jacobian(full(x), minv, win, arrays, joint, weight, **args), np.float64)
        return j.reshape(-1, 32)[:, idx]

    x0 = np.clip(base[idx], lo + 1e-6, hi - 1e-6)
    sol = least_squares(fun, x0, jac=jac, bounds=(lo, hi), x_scale="jac", max_nfev=max_nfev or MAX_NFEV, xtol=1e-10, ftol=1e-12)
    out = base.copy()
    out[idx] = sol.x
    return out.reshape(8, 4)


def identify_coupled(ctx, own: np.ndarray, theta_final: np.ndarray, single: dict | None = None, servo_dt_s: float = 0.0,
                     progress=print) -> dict:
    """The coupled fit on each joint's own windows (own (N, 8) bool, ttjax.sysid_robot.single.own_windows), all
    episodes and per fold; held-out errors on the held-out episodes' own windows and on all windows. The speed
    clip is the selection's (theta_final (8, 5)), the slew starts at the published acceleration limits.
    -> {"p" (8, 4), "p_folds" (F, 8, 4), "const" (kp, c, amax, vmax (8,) each, max_delay_s), "fitted" (8,) bool, "delay_s", "kp_scale", "c_scale", "slew_qdd_max",
    "holdout_own" {"q", "qd"} (8,) RMSE, "holdout_all" {"q", "qd"} (8,) RMSE, "own_windows" (8,)}."""
    from ttjax.sysid_robot import model as M

    w = ctx.windows
    kp0, c0 = nominal_gains()
    const = {"kp": kp0.astype(np.float32), "c": c0.astype(np.float32),
             "amax": np.asarray(ctx.default[:, M.AMAX], np.float32),
             "vmax": np.asarray(theta_final[:, M.VMAX], np.float32), "max_delay_s": float(ctx.hi[0, M.DELAY])}
    arrays = {k: jnp.asarray(v) for k, v in const.items() if k != "max_delay_s"}
    rows = np.flatnonzero(own.any(axis=1))
    fitted = own.any(axis=0)
    out = {"fitted": fitted, "own_windows": own.sum(axis=0)}
    if not len(rows):
        return out
    sub = w.subset(rows)
    win = M.as_arrays(sub)
    minv_all = inverse_mass_matrices(w.q[:, 0])
    minv = jnp.asarray(minv_all[rows], jnp.float32)
    joint = jnp.asarray(np.argmax(own[rows], axis=1), jnp.int32)
    p = start_of(theta_final, single, np.linalg.inv(minv_all[rows]), np.asarray(joint), kp0, c0)
    p = grid_start(p, win, minv, arrays, own[rows], w.dt_s, w.history, servo_dt_s)
    progress(f"[sysid-robot] coupled fit: grid start delays (ms) {np.round(p[:, 2] * 1e3, 2).tolist()}, kp x "
             f"{np.round(np.exp(p[:, 0]), 3).tolist()}")
    all_w = jnp.asarray(ctx.weights[-1, rows], jnp.float32)
    p = profile_start(p, win, minv, const, joint, all_w, own[rows], w.dt_s, w.history, servo_dt_s)
    progress(f"[sysid-robot] coupled fit: delay profile start (ms) {np.round(p[:, 2] * 1e3, 2).tolist()}, kp x "
             f"{np.round(np.exp(p[:, 0]), 3).tolist()}")
    free = np.repeat(fitted[:, None], 4, axis=1)
    n_f = ctx.weights.shape[0] - 1
    p_all = fit(win, minv, const, joint, all_w, w.dt_s, w.history, p, free, servo_dt_s)
    # Again around that fit, finer, and the delays are the profile's (each joint's lowest own-window objective with
    # the gains refitted, to REFINE_DELAY_S's 0.5 ms): least squares with the delays free walks the valley and
    # trades a joint's delay against the other joints' windows (on the cell j1 back to 14.8 ms, +12 %, where the
    # profile has 13.8 ms at a lower own-window objective).
    p = profile_start(p_all, win, minv, const, joint, all_w, own[rows], w.dt_s, w.history, servo_dt_s,
                      offsets=REFINE_DELAY_S)
    held = free.copy()
    held[:, 2] = False
    p_all = fit(win, minv, const, joint, all_w, w.dt_s, w.history, p, held, servo_dt_s, max_nfev=REFINE_NFEV)
    progress(f"[sysid-robot] coupled fit on the single-joint windows: delays (ms) {np.round(p_all[:, 2] * 1e3, 2).tolist()}")
    folds = []
    for f in range(n_f):     # the folds from the all-episode fit (the start the held-out errors should not depend on)
        folds.append(fit(win, minv, const, joint, jnp.asarray(ctx.weights[f, rows], jnp.float32), w.dt_s, w.history,
                         p_all, free, servo_dt_s, max_nfev=FOLD_NFEV))
    p_folds = np.stack(folds)
    progress(f"[sysid-robot] coupled fit, folds: delays (ms) min {np.round(p_folds[:, :, 2].min(0) * 1e3, 2).tolist()} "
             f"max {np.round(p_folds[:, :, 2].max(0) * 1e3, 2).tolist()}")
    # Held out: each window scored with the fit of its episode's fold.
    win_all, minv_full = M.as_arrays(w), jnp.asarray(minv_all, jnp.float32)
    sse = [np.asarray(a) for a in _window_sse(jnp.asarray(p_folds[0], jnp.float32), minv_full, win_all, arrays,
                                              dt_s=w.dt_s, history=w.history, servo_dt_s=servo_dt_s)]
    held = [np.zeros_like(a) for a in sse]
    for f in range(len(p_folds)):
        e = sse if f == 0 else [np.asarray(a) for a in _window_sse(jnp.asarray(p_folds[f], jnp.float32), minv_full, win_all,
                                                                    arrays, dt_s=w.dt_s, history=w.history,
                                                                    servo_dt_s=servo_dt_s)]
        mine = ctx.fold_of_window == f
        for h, a in zip(held, e):
            h[mine] = a[mine]
    n_tick = w.length

    def pooled(a, mask):
        return np.sqrt((a * mask).sum(0) / np.maximum(mask.sum(0) * n_tick, 1))
    ones = np.ones_like(own, dtype=float)
    out.update(p=p_all, p_folds=p_folds, const=const, delay_s=p_all[:, 2], kp_scale=np.exp(p_all[:, 0]), c_scale=np.exp(p_all[:, 1]),
               slew_qdd_max=const["amax"] * np.exp(p_all[:, 3]), vmax=const["vmax"], servo_dt_s=servo_dt_s,
               holdout_own={"q": pooled(held[0], own), "qd": pooled(held[1], own)},
               holdout_all={"q": pooled(held[0], ones), "qd": pooled(held[1], ones)})
    return out


SPREAD_OFFSETS_S = np.arange(-6e-3, 6e-3 + 1e-9, 2.5e-4)


def episode_delays(ctx, cfit: dict, own: np.ndarray) -> dict:
    """The delay spread test (ttjax.sysid_robot.spread.spread_test) of the coupled fit cfit on each joint's own
    windows (own (N, 8) bool): the objective at the fitted delays + SPREAD_OFFSETS_S (all joints moved together; a
    joint's own windows are its own delay's), per episode and half."""
    from ttjax.sysid_robot import model as M
    from ttjax.sysid_robot import spread as SP

    w = ctx.windows
    rows = np.flatnonzero(own.any(axis=1))
    sub = w.subset(rows)
    win = M.as_arrays(sub)
    minv = jnp.asarray(inverse_mass_matrices(sub.q[:, 0]), jnp.float32)
    arrays = {k: jnp.asarray(v) for k, v in cfit["const"].items() if k != "max_delay_s"}
    sse = np.zeros((len(SPREAD_OFFSETS_S), len(w.episode), 8))
    for g, dd in enumerate(SPREAD_OFFSETS_S):
        p = np.asarray(cfit["p"], np.float64).copy()
        p[:, 2] = np.clip(p[:, 2] + dd, 0.0, cfit["const"]["max_delay_s"])
        sse[g, rows] = np.asarray(_window_sse(jnp.asarray(p, jnp.float32), minv, win, arrays, dt_s=w.dt_s,
                                              history=w.history, servo_dt_s=float(cfit["servo_dt_s"]))[2])
    return SP.spread_test(sse, SPREAD_OFFSETS_S, np.asarray(cfit["p"])[:, 2], w, ctx.eps, mask=own)


def step_response(p: np.ndarray, limits, vmax, dt_s: float, servo_dt_s: float = 0.0) -> dict:
    """The fitted coupled model's step response (ttjax.sysid_robot.steps' commands, at the reference pose) ->
    steps.step_time_constants' {joint: {"tau_s", "dead_s"}} (the issue's bar: like with like)."""
    from ttjax.robot import home_q
    from ttjax.robot.joint_log import JointLog
    from ttjax.sysid_robot import steps

    kp0, c0 = nominal_gains()
    sc = steps.step_commands(limits, dt_s)
    n, length = sc.shape[:2]
    h = 0
    win = {"q": jnp.broadcast_to(jnp.asarray(home_q(), jnp.float32), (n, length + 1, 8)),
           "qd": jnp.zeros((n, length + 1, 8), jnp.float32), "qdd0": jnp.zeros((n, 8), jnp.float32),
           "cmd": jnp.asarray(np.concatenate([sc[:, :1] * 0, sc], axis=1), jnp.float32)}
    const = {"kp": jnp.asarray(kp0, jnp.float32), "c": jnp.asarray(c0, jnp.float32),
             "amax": jnp.asarray(limits.qdd_max, jnp.float32), "vmax": jnp.asarray(vmax, jnp.float32)}
    minv = jnp.asarray(inverse_mass_matrices(np.broadcast_to(home_q(), (n, 8))), jnp.float32)
    q, qd = simulate(jnp.asarray(p, jnp.float32), minv, win, const, dt_s, h + 1, servo_dt_s)
    q = np.concatenate([np.broadcast_to(home_q(), (n, 1, 8)), np.asarray(q, np.float64)], axis=1)[:, :length]
    qd = np.concatenate([np.zeros((n, 1, 8)), np.asarray(qd, np.float64)], axis=1)[:, :length]
    log = JointLog(source="<coupled>", episode=tuple(map(str, range(n))), t_s=np.broadcast_to(np.arange(length) * dt_s, (n, length)),
                   cmd=sc.astype(np.float64), q=q, qd=qd, valid=np.ones((n, length), bool), line=np.zeros((n, length), int))
    return steps.step_time_constants(log, limits, dt_s)
