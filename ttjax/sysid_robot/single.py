"""The second-order term identified where one joint moves alone: actuator lag told apart from delay.

On windows where many joints move, a per-joint surrogate meets the chain's coupling (the arm's reaction
on the carriage, the wrist's inertia) and the friction of the other joints, and a first order with a
longer delay predicts them as well as the joint's own second order with its true delay: the fit cannot
tell lag from delay there. Where only joint j is commanded (every other joint's command under
QUIET_FRACTION of its speed limit over the window and its history, joint j's over EXCITED_FRACTION),
the joint's response is its own: the other joints hold still, so the chain adds the fixed inertia of
that pose, which is what a per-joint surrogate can be. And only where the joint's command stays under
LINEAR_FRACTION of its speed limit: in larger steps the acceleration limits bind through the ramps and the
pose (the inertia, gravity's stiffness) moves, and on the MJCF's own dynamics-mode logs a second order +
delay fitted to 60 % steps went to first order with a 2-3x delay on j2, j4, j5 (10-30 % steps: every
joint's natural frequency and damping within 2 % of its step response's, see docs/sysid_robot.md).
And only windows that begin with the joint moving: a start from rest begins with the dry friction's
breakaway (the position target must pull frictionloss / kp ahead first: 4-10 ms into a ramp on the
cell), which a surrogate without friction reads as delay (on the cell's logs +0.5-4 ms).

The test is the selection's (select.paired): per joint, on its single-joint windows only, 4-fold by
episode, first order + delay against second order + delay, both fitted on the training folds' single-joint
windows and scored on the held-out episodes' ones; the term is taken where z > SIGNIFICANCE_Z and the
held-out RMSE cut > MIN_RELATIVE_GAIN. A taken joint's time constant, natural frequency and delay are the
second-order fit on all its single-joint windows (its limits stay as the selection left them), unless that
raises its held-out RMSE on all windows by over MIN_RELATIVE_GAIN (`apply`): the surrogate the env loads
does not trade tracking for physical values. Tested joints' fits are reported either way. A joint
with single-joint windows in fewer than MIN_EPISODES episodes, or in fewer than two folds, is not tested
(recorded as such).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ttjax.sysid_robot import fit as F
from ttjax.sysid_robot import model as M
from ttjax.sysid_robot import select as S

QUIET_FRACTION = 0.01     # another joint counts as still below this x its speed limit (command)
EXCITED_FRACTION = 0.05   # the joint counts as excited above this x its speed limit (command)
LINEAR_FRACTION = 0.35    # ... and as linear up to this x (larger steps: the limits bind, the pose moves)
MOVING_FRACTION = 0.2     # the joint moving at the window's start at this x its peak command (no breakaway)
MIN_EPISODES = 3
LM_ITERATIONS = 40


def own_windows(windows, qd_max) -> np.ndarray:
    """(N, 8) bool: window n is joint j's own (only j commanded over the window and its history, at
    EXCITED_FRACTION to LINEAR_FRACTION of its speed limit, and j moving at the window's first tick at
    over MOVING_FRACTION of that peak command)."""
    peak = np.abs(windows.cmd).max(axis=1) / np.asarray(qd_max)[None]        # (N, 8)
    quiet = peak <= QUIET_FRACTION
    n_j = peak.shape[1]
    others_quiet = np.stack([np.delete(quiet, j, axis=1).all(axis=1) for j in range(n_j)], axis=1)
    moving = np.abs(windows.qd[:, 0]) / np.asarray(qd_max)[None] > MOVING_FRACTION * peak
    return (peak > EXCITED_FRACTION) & (peak <= LINEAR_FRACTION) & others_quiet & moving


def _fit(terms: np.ndarray, start: np.ndarray, own: np.ndarray, ctx: S.Context):
    """Fold and all-window fits (F + 1, 8, 5) of a term set on each joint's own windows, from a grid
    start on them; the limits at the robot's published ones (a fitted acceleration limit is the surrogate's
    clip of its own acceleration, which a second order's overshoot would meet where the robot's slew limit on
    the command does not: j6 on the cell fitted 35 ms of delay with the selection's 44.5 rad/s^2, 22.6 ms
    with the published 52.4)."""
    free, second = S.masks(terms)
    free[:, M.VMAX] = free[:, M.AMAX] = False
    start = start.copy()
    start[:, [M.VMAX, M.AMAX]] = ctx.default[:, [M.VMAX, M.AMAX]]
    w = ctx.windows
    rows = np.flatnonzero(own.any(axis=1))
    sub = w.subset(rows)
    delays = np.arange(0.0, ctx.hi[0, M.DELAY] + 1e-9, F.DELAY_GRID_STEP_S)
    zetas = np.asarray(F.ZETA_GRID) if second.any() else np.ones(1)
    tau, dly, zeta = (a.ravel() for a in np.meshgrid(F.TAU_GRID_S, delays, zetas, indexing="ij"))
    thetas = np.repeat(start[None], len(tau), axis=0)
    thetas[:, :, M.TAU], thetas[:, :, M.DELAY] = tau[:, None], dly[:, None]
    thetas[:, :, M.WN] = np.where(second, np.clip(2 * zeta[:, None] / tau[:, None], ctx.lo[:, M.WN], ctx.hi[:, M.WN]),
                                  start[:, M.WN])
    sse = (F.grid_sse(thetas, second, sub, ctx.limits) * own[rows][None]).sum(axis=1)      # (G, 8)
    theta0 = thetas[np.argmin(sse, axis=0), np.arange(start.shape[0])]
    weights = ctx.weights[:, :, None] * own[None].astype(np.float32)                        # (F + 1, N, 8)
    thetas, _ = F.levenberg_marquardt(jnp.asarray(np.repeat(theta0[None], len(weights), 0)), jnp.asarray(free),
                                      jnp.asarray(second), jnp.asarray(weights), ctx.arrays, ctx.limits,
                                      jnp.asarray(ctx.lo), jnp.asarray(ctx.hi), dt_s=w.dt_s, history=w.history,
                                      n_iter=LM_ITERATIONS)
    return np.asarray(thetas), second


def _holdout(thetas: np.ndarray, second: np.ndarray, own: np.ndarray, ctx: S.Context) -> np.ndarray:
    """(E, 8) held-out objective SSE per episode on each joint's own windows."""
    w = ctx.windows
    obj = np.asarray(F.fold_errors(jnp.asarray(thetas[:-1]), jnp.asarray(second), ctx.arrays, ctx.limits,
                                   dt_s=w.dt_s, history=w.history)[0])                      # (F, N, 8)
    held = obj[ctx.fold_of_window, np.arange(obj.shape[1])] * own
    return S.per_episode(held, ctx)


def second_order_on_own_windows(final: S.Evaluation, ctx: S.Context) -> dict:
    """The test above on top of the selection's final model -> a record per joint and, where taken, the
    second-order parameters: {"own_windows" (8,), "episodes" (8,), "tested" (8,) bool, "z", "gain", "taken"
    (8,) bool, "theta" (8, 5) (taken joints' rows replaced), "theta_folds" (F, 8, 5), "first_order"
    (8, 5), "second_order" (8, 5)}."""
    w = ctx.windows
    qd_max = ctx.default[:, M.VMAX]
    own = own_windows(w, qd_max)
    n_j = own.shape[1]
    eps_of = lambda j: np.unique(w.episode[own[:, j]])  # noqa: E731
    folds_of = lambda j: np.unique(ctx.fold_of_window[own[:, j]])  # noqa: E731
    n_eps = np.array([len(eps_of(j)) for j in range(n_j)])
    tested = (n_eps >= MIN_EPISODES) & np.array([len(folds_of(j)) >= 2 for j in range(n_j)])
    out = {"own_windows": own.sum(axis=0), "episodes": n_eps, "tested": tested, "z": np.zeros(n_j),
           "gain": np.zeros(n_j), "taken": np.zeros(n_j, bool), "theta": final.theta.copy(),
           "theta_folds": final.theta_folds.copy(), "first_order": None, "second_order": None}
    if not tested.any():
        return out
    own_t = own & tested[None]
    start = final.theta.copy()
    first, sec1 = _fit(np.zeros((n_j, len(S.TERMS)), bool), start, own_t, ctx)
    terms2 = np.zeros((n_j, len(S.TERMS)), bool)
    terms2[:, S.SECOND] = True
    second, sec2 = _fit(terms2, start, own_t, ctx)
    base, new = _holdout(first, sec1, own_t, ctx), _holdout(second, sec2, own_t, ctx)
    ticks = S.per_episode(own_t.astype(float), ctx) * w.length                               # (E, 8)
    z, gain = np.zeros(n_j), np.zeros(n_j)
    for j in np.flatnonzero(tested):
        zj, gj = S.paired(base[:, j:j + 1], new[:, j:j + 1], ticks[:, j], ctx.eps[j:j + 1])
        z[j], gain[j] = zj[0], gj[0]
    taken = tested & S.passes(z, gain)
    keep = [M.TAU, M.DELAY, M.WN]
    theta, folds = final.theta.copy(), final.theta_folds.copy()
    for j in np.flatnonzero(taken):
        theta[j, keep] = second[-1, j, keep]
        folds[:, j, keep] = second[:-1, j, keep]
    out.update(z=z, gain=gain, taken=taken, theta=theta, theta_folds=folds, first_order=first[-1],
               second_order=second[-1], second_order_folds=second[:-1])
    return out


def apply(final: S.Evaluation, single: dict, ctx: S.Context) -> tuple[S.Evaluation, dict]:
    """The selection's final model with the single-joint second order on the joints that took it, unless
    that raises the joint's pooled held-out RMSE on all windows by over MIN_RELATIVE_GAIN (the joint's own lag
    and delay predict the logs' multi-joint motion worse than the selection's fit: the chain's coupling; on
    the cell j3 and j4 lose 69-77 % there with a paired z of only -0.1..-0.5, the loss sits in a few
    episodes, so the guard is on the RMSE, not on z) -> (final Evaluation, single with
    "all_windows_z", "all_windows_gain", "refused" (8,) and "kept" (8,) added)."""
    n_j = final.theta.shape[0]
    single = dict(single, all_windows_z=np.zeros(n_j), all_windows_gain=np.zeros(n_j), refused=np.zeros(n_j, bool),
                  kept=np.zeros(n_j, bool))
    if not single["taken"].any():
        return final, single

    def with_joints(which):
        terms = final.terms.copy()
        terms[which, S.SECOND] = True
        theta, folds = final.theta.copy(), final.theta_folds.copy()
        keep = [M.TAU, M.DELAY, M.WN]
        for j in np.flatnonzero(which):
            theta[j, keep] = single["second_order"][j, keep]
            folds[:, j, keep] = single["second_order_folds"][:, j, keep]
        return S.evaluation_of(terms, np.concatenate([folds, theta[None]]), ctx)

    cand = with_joints(single["taken"])
    z, gain = S.paired(final.holdout, cand.holdout, cand.ticks, ctx.eps)
    refused = single["taken"] & (gain < -S.MIN_RELATIVE_GAIN)
    kept = single["taken"] & ~refused
    single.update(all_windows_z=z, all_windows_gain=gain, refused=refused, kept=kept)
    if not kept.any():
        return final, single
    return (cand if not refused.any() else with_joints(kept)), single
