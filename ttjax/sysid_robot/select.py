"""The acceptance discipline of the ball's sysid, per joint: k-fold cross-validation by episode, a term
taken only when the held-out error falls significantly.

The test (per joint): over episodes e, d_e = log(base_e / n_e + eps) - log(new_e / n_e + eps) of the
held-out objective SSE per tick, z = mean(d) / (sd(d) / sqrt(E)), ties (both under eps) left out; a term
passes with z > SIGNIFICANCE_Z and a held-out RMSE cut of at least MIN_RELATIVE_GAIN. Forward selection: each round every joint takes
the passing candidate with the largest cut; it stops when none passes. The time constant and the
command-to-motion delay are always fitted (the issue's per-joint quantities; the delay is bounded
at 0, where the control's fit puts it); the terms are the second-order term and the two limits.
"""

from __future__ import annotations

import dataclasses
import math

import jax.numpy as jnp
import numpy as np

from ttjax.sysid_robot import fit as F
from ttjax.sysid_robot import model as M

TERMS = ("second_order", "qd_max", "qdd_max")
SECOND, QD_MAX, QDD_MAX = range(3)
SIGNIFICANCE_Z = 3.0
MIN_RELATIVE_GAIN = 0.03
EPS_FRACTION = 1e-4           # errors below this x the joint's speed limit (per tick, rad/s or m/s) count as equal
LIMIT_START_QUANTILE = 0.999  # a limit term starts at this quantile of the measured |qd| or |qdd|
LIMIT_SLACK = 0.02            # a limit is a candidate only where the fit's simulation goes this far past the data


@dataclasses.dataclass
class Context:
    """What every evaluation shares: windows, their arrays, the folds, limits, bounds."""
    windows: object
    arrays: dict
    limits: object
    default: np.ndarray          # (8, 5) the robot's default parameters (limits from ttjax.robot.default_limits)
    lo: np.ndarray
    hi: np.ndarray
    weights: np.ndarray          # (F + 1, N): train windows of each fold, then all windows
    fold_of_window: np.ndarray   # (N,)
    eps: np.ndarray              # (8,) per-tick SSE floor of the test
    data_extremes: np.ndarray    # (2, 8) the measured largest |qd| and |qd change| / tick
    log: object = print


@dataclasses.dataclass
class Evaluation:
    """One term set's cross-validated fit. terms (8, 4) bool; theta (8, 5) on all episodes; holdout_*
    (E, 8) per-episode held-out SSE (objective, q, qd); ticks (E,) simulated ticks per episode."""
    terms: np.ndarray
    theta: np.ndarray
    theta_folds: np.ndarray
    holdout: np.ndarray
    holdout_q: np.ndarray
    holdout_qd: np.ndarray
    ticks: np.ndarray
    sim_extremes: np.ndarray     # (2, 8) the held-out simulations' largest |qd| and |qd change| / tick
    residual_qd: np.ndarray      # (N, W, 8) held-out qd residual of every window, model - measured


def make_context(windows, limits, default: np.ndarray, folds: int, seed: int, max_delay_s: float, log=print):
    rng = np.random.default_rng(seed)
    fold_of_episode = np.empty(windows.n_episodes, np.int64)
    fold_of_episode[rng.permutation(windows.n_episodes)] = np.arange(windows.n_episodes) % folds
    fold_of_window = fold_of_episode[windows.episode]
    weights = np.stack([(fold_of_window != f).astype(np.float32) for f in range(folds)]
                       + [np.ones(len(fold_of_window), np.float32)])
    lo, hi = F.bounds(default, max_delay_s)
    eps = (EPS_FRACTION * default[:, M.VMAX]) ** 2
    qd = windows.qd.reshape(-1, windows.qd.shape[-1])
    extremes = np.stack([np.abs(qd).max(0), (np.abs(np.diff(windows.qd, axis=1)).max((0, 1)) / windows.dt_s)])
    return Context(windows=windows, arrays=M.as_arrays(windows), limits=limits, default=default, lo=lo, hi=hi,
                   weights=weights, fold_of_window=fold_of_window, eps=eps, data_extremes=extremes, log=log)


def masks(terms: np.ndarray):
    """(free (8, 5), second (8,)) of a term set: the time constant and the delay always free."""
    free = np.zeros((terms.shape[0], len(M.PARAMS)), bool)
    free[:, M.TAU] = free[:, M.DELAY] = True
    free[:, M.WN], free[:, M.VMAX], free[:, M.AMAX] = terms[:, SECOND], terms[:, QD_MAX], terms[:, QDD_MAX]
    return free, terms[:, SECOND].copy()


def _limit_starts(ctx: Context) -> tuple[np.ndarray, np.ndarray]:
    w = ctx.windows
    vmax = np.quantile(np.abs(w.qd).reshape(-1, w.qd.shape[-1]), LIMIT_START_QUANTILE, axis=0)
    acc = np.abs(np.diff(w.qd, axis=1)).reshape(-1, w.qd.shape[-1]) / w.dt_s
    amax = np.quantile(acc, LIMIT_START_QUANTILE, axis=0)
    return vmax, amax


def per_episode(window_sse: np.ndarray, ctx: Context) -> np.ndarray:
    """(N, 8) -> (E, 8) sums over each episode's windows."""
    out = np.zeros((ctx.windows.n_episodes, window_sse.shape[-1]))
    np.add.at(out, ctx.windows.episode, window_sse)
    return out


def evaluate(terms: np.ndarray, start: np.ndarray, ctx: Context) -> Evaluation:
    """Cross-validated fit of a term set from `start` (8, 5): parameters of terms not in the set stay
    at the defaults; newly freed limits start at the data's quantile."""
    free, second = masks(terms)
    theta = np.where(free, start, ctx.default).astype(np.float32)
    theta[:, M.WN] = np.where(second, start[:, M.WN], ctx.default[:, M.WN])
    vmax0, amax0 = _limit_starts(ctx)
    new_v = free[:, M.VMAX] & (start[:, M.VMAX] == ctx.default[:, M.VMAX])
    new_a = free[:, M.AMAX] & (start[:, M.AMAX] == ctx.default[:, M.AMAX])
    theta[:, M.VMAX] = np.where(new_v, np.clip(vmax0, ctx.lo[:, M.VMAX], ctx.hi[:, M.VMAX]), theta[:, M.VMAX])
    theta[:, M.AMAX] = np.where(new_a, np.clip(amax0, ctx.lo[:, M.AMAX], ctx.hi[:, M.AMAX]), theta[:, M.AMAX])
    w = ctx.windows
    theta = F.grid_start(theta, free, second, w, ctx.limits, ctx.lo, ctx.hi)
    n_rows = ctx.weights.shape[0]
    thetas, _ = F.levenberg_marquardt(jnp.asarray(np.repeat(theta[None], n_rows, 0)), jnp.asarray(free),
                                      jnp.asarray(second), jnp.asarray(ctx.weights), ctx.arrays, ctx.limits,
                                      jnp.asarray(ctx.lo), jnp.asarray(ctx.hi), dt_s=w.dt_s, history=w.history)
    return evaluation_of(terms, np.asarray(thetas), ctx)


def evaluation_of(terms: np.ndarray, thetas: np.ndarray, ctx: Context) -> Evaluation:
    """The Evaluation of fitted parameters: thetas (F + 1, 8, 5), each fold's then all episodes'."""
    w = ctx.windows
    second = masks(terms)[1]
    obj, eq, eqd, vmax, amax, res = (np.asarray(a) for a in F.fold_errors(jnp.asarray(thetas[:-1]), jnp.asarray(second), ctx.arrays,
                                                         ctx.limits, dt_s=w.dt_s, history=w.history))
    pick = lambda a: a[ctx.fold_of_window, np.arange(a.shape[1])]  # noqa: E731  held-out fold of each window
    ticks = np.bincount(w.episode, minlength=w.n_episodes) * w.length
    return Evaluation(terms=terms.copy(), theta=thetas[-1], theta_folds=thetas[:-1], holdout=per_episode(pick(obj), ctx),
                      holdout_q=per_episode(pick(eq), ctx), holdout_qd=per_episode(pick(eqd), ctx), ticks=ticks,
                      sim_extremes=np.stack([pick(vmax).max(0), pick(amax).max(0)]), residual_qd=pick(res))


def errors_of(theta: np.ndarray, second: np.ndarray, ctx: Context) -> dict:
    """Per-episode SSE (objective, q, qd) and the qd residual (N, W, 8) of one fixed theta (8, 5) on every
    window (no fit: all held out). Run as F copies, the shape `evaluate` compiled."""
    w = ctx.windows
    rows = jnp.asarray(np.repeat(theta[None], ctx.weights.shape[0] - 1, 0))
    obj, eq, eqd, _, _, res = (np.asarray(a)[0] for a in F.fold_errors(rows, jnp.asarray(second), ctx.arrays,
                                                                       ctx.limits, dt_s=w.dt_s, history=w.history))
    return {"holdout": per_episode(obj, ctx), "holdout_q": per_episode(eq, ctx), "holdout_qd": per_episode(eqd, ctx),
            "residual_qd": res}


def paired(base: np.ndarray, new: np.ndarray, ticks: np.ndarray, eps: np.ndarray):
    """Per joint (z (8,), gain (8,)) of new against base, both (E, 8) per-episode SSE."""
    n = np.maximum(ticks, 1)[:, None]
    # Ties drop out (as in a signed-rank test): episodes where both errors are under the floor, e.g. a
    # joint that stood still through an episode of another joint's steps.
    ok = (ticks[:, None] > 0) & (np.maximum(base, new) / n > eps)
    d = np.log(base / n + eps) - np.log(new / n + eps)
    z = np.zeros(base.shape[1])
    for j in range(base.shape[1]):
        dj = d[ok[:, j], j]
        if len(dj) > 1:
            z[j] = dj.mean() / (dj.std(ddof=1) / math.sqrt(len(dj)) + 1e-30)
    gain = 1.0 - np.sqrt(new.sum(0) / np.maximum(base.sum(0), 1e-30))
    return z, gain


def passes(z: np.ndarray, gain: np.ndarray) -> np.ndarray:
    return (z > SIGNIFICANCE_Z) & (gain > MIN_RELATIVE_GAIN)


def forward_select(ctx: Context, base_tau: np.ndarray, max_rounds: int = len(TERMS)):
    """Forward selection of TERMS per joint on top of the first-order surrogate with its time constant and
    delay fitted -> (final Evaluation, that base Evaluation, the rounds' records)."""
    n_j = ctx.default.shape[0]
    start = ctx.default.copy()
    start[:, M.TAU] = base_tau
    current = evaluate(np.zeros((n_j, len(TERMS)), bool), start, ctx)
    base = current
    ctx.log(f"[sysid-robot] first order with delay: held-out RMSE qd {_rmse(current.holdout_qd, current)}, "
            f"tau {np.round(current.theta[:, M.TAU], 4).tolist()} s, delay {np.round(current.theta[:, M.DELAY], 4).tolist()} s")
    rounds = []
    for r in range(max_rounds):
        record, best_gain, choice, cands = {"round": r + 1, "candidates": {}}, np.zeros(n_j), np.full(n_j, -1), {}
        for k, term in enumerate(TERMS):
            lacking = ~current.terms[:, k]
            if k != SECOND:   # a limit: only where the fit's simulation goes past what the joint was measured doing
                reached = current.sim_extremes[k - 1] > (1 + LIMIT_SLACK) * ctx.data_extremes[k - 1]
                if not (lacking & reached).any():
                    record["candidates"][term] = {"skipped": "the fitted surrogate never goes past the measured "
                                                  + ("speed" if k == QD_MAX else "acceleration")}
                    continue
                lacking &= reached
            if not lacking.any():
                continue
            terms = current.terms.copy()
            terms[:, k] = True
            ev = evaluate(terms, current.theta, ctx)
            z, gain = paired(current.holdout, ev.holdout, ev.ticks, ctx.eps)
            ok = lacking & passes(z, gain)
            record["candidates"][term] = {"paired_z": z.tolist(), "relative_gain": gain.tolist(),
                                          "passes": ok.tolist()}
            ctx.log(f"[sysid-robot] round {r + 1} {term}: gain {np.round(gain, 3).tolist()} z {np.round(z, 1).tolist()}")
            better = ok & (gain > best_gain)
            choice, best_gain = np.where(better, k, choice), np.where(better, gain, best_gain)
            cands[k] = ev
        taken = choice >= 0
        record["taken"] = {name: TERMS[c] for name, c in zip(_names(), choice) if c >= 0}
        rounds.append(record)
        if not taken.any():
            break
        terms = current.terms.copy()
        terms[np.flatnonzero(taken), choice[taken]] = True
        merged = np.where(taken[:, None], np.stack([cands[c].theta[j] if c >= 0 else current.theta[j]
                                                    for j, c in enumerate(choice)]), current.theta)
        if len(set(choice[taken].tolist())) == 1 and np.array_equal(terms, cands[choice[taken][0]].terms):
            current = cands[choice[taken][0]]
        else:
            current = evaluate(terms, merged, ctx)
        ctx.log(f"[sysid-robot] round {r + 1} takes {record['taken']}")
    return current, base, rounds


def _names():
    from ttjax.robot.limits import JOINT_NAMES
    return JOINT_NAMES


def _rmse(sse: np.ndarray, ev: Evaluation) -> list:
    return np.round(np.sqrt(sse.sum(0) / ev.ticks.sum()), 4).tolist()
