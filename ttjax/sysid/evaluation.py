"""One batch of effect sets fitted on a set of trajectories (`evaluate`): in-sample fit, k-fold
held-out error and forecast error, each set an Evaluation. All sets, folds and forecasts are one batch
of independent problems for `fit.Fitter`.

Held-out error: k-fold cross-validation over trajectories for the shared parameters.
Forecast error: a held-out trajectory's own quantities fitted on its part before the
first bounce, the rest (across the impact) predicted.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ttjax import ball
from ttjax.sysid import effects as E
from ttjax.sysid.problem import LoopConfig, Problem


@dataclasses.dataclass
class Evaluation:
    """One effect set on a set of trajectories: fitted values and per-trajectory errors."""

    effects: tuple[str, ...]
    shared: np.ndarray               # (q,)
    shared_cov: np.ndarray           # (q, q)
    local: np.ndarray                # (n, p)
    local_sd: np.ndarray
    insample_sse: np.ndarray         # (n,) squared 3-D distance sums over inliers
    count: np.ndarray                # (n,)
    holdout_sse: np.ndarray | None = None
    forecast_sse: np.ndarray | None = None
    forecast_count: np.ndarray | None = None
    n_params: int = 0
    nonfinite: int = 0
    law_local: np.ndarray | None = None   # with an explanation of last resort: the laws' stage's own (n, p)

    @property
    def rmse(self) -> float:
        return float(np.sqrt(self.insample_sse.sum() / self.count.sum()))

    @property
    def holdout_rmse(self) -> float | None:
        return None if self.holdout_sse is None else float(np.sqrt(self.holdout_sse.sum() / self.count.sum()))

    @property
    def forecast_rmse(self) -> float | None:
        if self.forecast_sse is None:
            return None
        return float(np.sqrt(self.forecast_sse.sum() / max(self.forecast_count.sum(), 1)))

    @property
    def bic(self) -> float:
        n_obs = 3.0 * self.count.sum()
        return float(n_obs * math.log(self.insample_sse.sum() / n_obs) + self.n_params * math.log(n_obs))


def _sse(problem: Problem, rows_traj, shared_rows, local_rows, mask_rows):
    data = {k: v[rows_traj] for k, v in problem.data.items()}
    r = problem.fitter.residuals(shared_rows, local_rows, data)
    d2 = np.sum(r.astype(np.float64) ** 2, -1)
    d2 = np.where(mask_rows > 0, d2, 0.0)
    return np.nan_to_num(d2, nan=1e6).sum(1), (mask_rows > 0).sum(1)


@dataclasses.dataclass(frozen=True)
class _Batch:
    """The rows of one `evaluate` call: every set's copy of trajectories `idx`, set after set."""

    effect_sets: list
    n: int                      # trajectories per set
    rows_traj: np.ndarray       # (R,) trajectory of each row
    group: np.ndarray           # (R,) set of each row
    data: dict
    inl: np.ndarray             # (R, L) inlier weights
    fs: np.ndarray              # (sets, q) free shared parameters
    fl: np.ndarray              # (sets, p) free own quantities
    fl_law: np.ndarray          # (sets, p) those of the set's laws (no scatter)
    scatter: np.ndarray         # (sets,): which sets have a second stage

    @staticmethod
    def of(problem: Problem, effect_sets: list[tuple[str, ...]], idx: np.ndarray) -> "_Batch":
        c_sets, n = len(effect_sets), len(idx)
        masks = [E.free_masks(s) for s in effect_sets]
        fs = np.stack([m[0] for m in masks])
        fl = np.stack([m[1] for m in masks])
        # A set with an explanation of last resort (a scatter of each event) is fitted in two stages:
        # its laws (shared values and the trajectories' other quantities) without the scatter, then the
        # trajectories' own quantities with the scatter, given the laws. The scatter describes what the
        # laws leave; it may not bend them (a per-throw tilt of the bounce's normal traded against the
        # restitution's speed law on the MPI throws and made their forecast worse). The laws' stage keeps
        # its own quantities (Evaluation.law_local): a later fit warm from the set (`_warm`) starts its
        # laws there, where the laws' optimum is.
        fl_law = np.stack([E.free_masks(E.law_effects(s))[1] for s in effect_sets])
        rows_traj = np.tile(idx, c_sets)
        return _Batch(effect_sets, n, rows_traj, np.repeat(np.arange(c_sets), n),
                      {k: v[rows_traj] for k, v in problem.data.items()}, problem.inlier[rows_traj],
                      fs, fl, fl_law, np.any(fl & ~fl_law, axis=1))


def _bounds(problem: Problem) -> dict:
    return dict(lo=problem.lo, hi=problem.hi, local_lo=problem.local_lo, local_hi=problem.local_hi)


def _cold_start(problem: Problem, n_sets: int, idx: np.ndarray, config: LoopConfig) -> list:
    """Cold start in two stages: each trajectory's own state from its flight before the first
    bounce (an easy, bounce-free problem), then everything; a guess that puts the simulated
    bounce in the wrong place otherwise costs many damped iterations. Returns the warm starts of
    `n_sets` sets and keeps the states in problem.early_local."""
    early = problem.fitter.fit(problem.shared0, problem.local_init[idx], {k: v[idx] for k, v in problem.data.items()},
                               np.zeros(E.N_SHARED, bool), E.free_masks(())[1], np.zeros(len(idx)),
                               problem.early[idx], problem.seg.noise_floor_m, max_iterations=config.iterations_forecast,
                               local_lo=problem.local_lo, local_hi=problem.local_hi)
    if problem.early_local is None:
        problem.early_local = np.full_like(problem.local_init, np.nan)
    problem.early_local[idx] = early.local
    return [(problem.shared0, early.local) for _ in range(n_sets)]


def _fit_sets(problem: Problem, config: LoopConfig, b: _Batch, warm: list, iterations: int | None,
              fixed_laws: bool, second_warm: list | None):
    """The in-sample fits: the laws' stage, then (sets with a scatter) the second stage given the laws.
    Returns (law, full, scatter_prior): the fitter's results of the laws' stage and of both stages."""
    f = problem.fitter
    kw = _bounds(problem)
    group = b.group
    start_local = np.concatenate([w[1] for w in warm])
    start_local = np.where((b.fl & ~b.fl_law)[group], 0.0, start_local)     # the laws see no scatter
    law = f.fit(np.stack([w[0] for w in warm]), start_local, b.data, b.fs, b.fl_law,
                np.ones(len(b.rows_traj)), b.inl, problem.seg.noise_floor_m, group=group,
                max_iterations=0 if fixed_laws else iterations or config.iterations_full, **kw)
    full = law
    scatter_prior = _scatter_prior(b.fl[group], problem.seg.noise_floor_m, config)    # None without a scatter
    if b.scatter.any():
        rows = b.scatter[group]
        sub = {k: v[rows] for k, v in b.data.items()}
        # ... from the laws' own quantities (the scatter at 0: where the laws moved, a scatter fitted
        # before is a worse start than none), or, in a round that keeps the laws as they are, from the
        # current fit's own quantities with its scatter (`second_warm`).
        second_start = (law.local if second_warm is None else np.concatenate(second_warm))[rows]
        second = f.fit(law.shared[group][rows], second_start, sub, np.zeros(E.N_SHARED, bool), b.fl[group][rows],
                       np.zeros(int(rows.sum())), b.inl[rows], problem.seg.noise_floor_m,
                       group=np.arange(int(rows.sum())), max_iterations=iterations or config.iterations_full,
                       local_prior=(scatter_prior[0][rows], scatter_prior[1][rows]), **kw)
        local, local_sd, cost = law.local.copy(), law.local_sd.copy(), law.cost.copy()
        local[rows], local_sd[rows], cost[rows] = second.local, second.local_sd, second.cost
        full = dataclasses.replace(law, local=local, local_sd=local_sd, cost=cost)
    return law, full, scatter_prior


def _evaluations(problem: Problem, b: _Batch, law, full) -> list["Evaluation"]:
    """Each set's Evaluation of the in-sample fits (no held-out or forecast errors yet)."""
    sse, cnt = _sse(problem, b.rows_traj, full.shared[b.group], full.local, b.inl)
    out = []
    n = b.n
    for c, s in enumerate(b.effect_sets):
        sl = slice(c * n, (c + 1) * n)
        out.append(Evaluation(s, full.shared[c], full.shared_cov[c], full.local[sl], full.local_sd[sl],
                              sse[sl], cnt[sl], n_params=E.n_parameters(s, n),
                              nonfinite=int((~np.isfinite(full.cost[sl])).sum()),
                              law_local=law.local[sl] if b.scatter[c] else None))
    return out


def _holdout(problem: Problem, config: LoopConfig, b: _Batch, idx: np.ndarray, law, full, scatter_prior):
    """Cross-validation: problem (set c, fold k) estimates theta on the other folds (one
    Gauss-Newton step of that problem from the all-trajectory optimum: the influence of fold k
    taken out), then fits the held-out trajectories' own quantities given it.
    Returns (theta_cv (sets * k, q), group_fc (R,), held-out sse (R,))."""
    f = problem.fitter
    k_folds = config.folds
    fold_rows = np.tile(problem.folds[idx], len(b.effect_sets))
    theta_cv = f.fold_shared(law.shared, law.local, b.data, b.fs, b.fl_law, b.inl, problem.seg.noise_floor_m,
                             b.group, fold_rows, k_folds, lo=problem.lo, hi=problem.hi)
    group_fc = b.group * k_folds + fold_rows
    frozen = np.zeros((len(theta_cv), E.N_SHARED), bool)
    fl_cv = np.repeat(b.fl, k_folds, 0)
    cv = f.fit(theta_cv, full.local, b.data, frozen, fl_cv, np.zeros(len(b.rows_traj)), b.inl,
               problem.seg.noise_floor_m, group=group_fc, max_iterations=config.iterations_cv,
               uncertainties=False, local_prior=scatter_prior, **_bounds(problem))
    sse_cv, _ = _sse(problem, b.rows_traj, theta_cv[group_fc], cv.local, b.inl)
    return theta_cv, group_fc, sse_cv


def _forecast(problem: Problem, config: LoopConfig, b: _Batch, idx: np.ndarray, law, theta_cv, group_fc):
    """Forecast: each trajectory with the theta of the fold that held it out, its own
    quantities fitted from scratch on the points before its first bounce only.
    They start from the trajectory's early-flight fit under the starting model where there is
    one (it saw the same early points only), spin at the prior's mean. Returns (sse (R,), count (R,))."""
    rows_traj = b.rows_traj
    prior = _spin_axis_prior(problem, law.local, rows_traj, b.group, problem.folds[idx])
    start = problem.local_init[rows_traj].copy()
    if problem.early_local is not None:
        known = np.all(np.isfinite(problem.early_local[rows_traj]), axis=1)
        start[known] = problem.early_local[rows_traj][known]
    spin = E.LOCAL_INDEX["spin0_radps"]
    start[:, spin] = np.where(b.fl[b.group][:, spin], prior[0][:, spin], 0.0)
    # A scatter of the bounce (bounce_scatter's normal tilt) is not known before the bounce: it stays at
    # the laws' own 0 (the starts hold no tilt, and it is not freed even where the fit's bounce comes
    # before the data's), so a set's forecast is its laws'.
    frozen = np.zeros((len(theta_cv), E.N_SHARED), bool)
    fc = problem.fitter.fit(theta_cv, start, b.data, frozen, np.repeat(b.fl_law, config.folds, 0),
                            np.zeros(len(rows_traj)), problem.early[rows_traj], problem.seg.noise_floor_m,
                            group=group_fc, max_iterations=config.iterations_forecast, uncertainties=False,
                            local_prior=prior, **_bounds(problem))
    late = (problem.late[rows_traj] & problem.forecast_ok[rows_traj][:, None]).astype(np.float32)
    return _sse(problem, rows_traj, theta_cv[group_fc], fc.local, late)


def evaluate(problem: Problem, effect_sets: list[tuple[str, ...]], idx: np.ndarray, config: LoopConfig,
             warm: list[tuple[np.ndarray, np.ndarray]] | None = None, cross_validate: bool = True,
             iterations: int | None = None, fixed_laws: bool = False,
             second_warm: list[np.ndarray] | None = None) -> list[Evaluation]:
    """Fit each effect set on trajectories `idx` (all at once), then optionally its k-fold
    held-out and forecast errors. `warm`: per set (shared (q,), local (n, p)) to start from.
    `fixed_laws`: the laws' stage of a set with an explanation of last resort keeps `warm` as it is
    (the current set's fit: the round that screens such explanations compares them with it alone).
    `second_warm`: per set, the (n, p) start of the second stage (with `fixed_laws`: the current fit's own
    quantities, the scatter it already has included; default the laws' stage's, the scatter at 0)."""
    b = _Batch.of(problem, effect_sets, idx)
    if warm is None:
        warm = _cold_start(problem, len(effect_sets), idx, config)
    law, full, scatter_prior = _fit_sets(problem, config, b, warm, iterations, fixed_laws, second_warm)
    out = _evaluations(problem, b, law, full)
    if not cross_validate:
        return out
    theta_cv, group_fc, sse_cv = _holdout(problem, config, b, idx, law, full, scatter_prior)
    sse_fc, cnt_fc = _forecast(problem, config, b, idx, law, theta_cv, group_fc)
    for c, ev in enumerate(out):
        sl = slice(c * b.n, (c + 1) * b.n)
        ev.holdout_sse = sse_cv[sl]
        ev.forecast_sse, ev.forecast_count = sse_fc[sl], cnt_fc[sl]
    return out


def _warm(ev: Evaluation) -> tuple[np.ndarray, np.ndarray]:
    """(shared, local) to start a fit from `ev`: with an explanation of last resort in it, the laws'
    stage's own quantities (the scatter at 0), where a laws' fit finds its optimum again."""
    return ev.shared, ev.local if ev.law_local is None else ev.law_local


def _scatter_prior(free_local_rows: np.ndarray, floor: float, config: LoopConfig):
    """Gaussian prior (mean 0) on the scatter quantities of rows where they are free: the bounce's
    normal tilt and restitution change (bounce_scatter, sd config.bounce_tilt_prior_rad and
    bounce_restitution_prior), its spin change (bounce_spin_scatter, sd config.bounce_spin_prior_radps) and
    the flight's drag offset (drag_scatter, sd config.drag_scatter_prior_per_m), in the fit's cost units;
    None where no row frees any. A random effect's prior: a throw's own values are pinned by its flight
    (after its bounce, for the bounce's) long before it matters; a flight without a bounce seen keeps the
    bounce's at the laws' 0."""
    rows = len(free_local_rows)
    prec = np.zeros((rows, E.N_LOCAL, E.N_LOCAL))
    prior_sd = {ball.TABLE_NORMAL_TILT: config.bounce_tilt_prior_rad,
                ball.TABLE_RESTITUTION_KICK: config.bounce_restitution_prior,
                ball.TABLE_SPIN_KICK: config.bounce_spin_prior_radps, ball.DRAG_KD_OFFSET: config.drag_scatter_prior_per_m}
    for slot in E.SCATTER_SLOTS:
        sd = prior_sd[slot]
        sl = E.LOCAL_INDEX[slot]
        on = free_local_rows[:, sl].any(axis=1)
        idx = np.arange(sl.start, sl.stop)
        prec[np.ix_(np.flatnonzero(on), idx, idx)] = (floor ** 2 / 3.0) / sd ** 2 * np.eye(len(idx))
    if not prec.any():
        return None
    return np.zeros((rows, E.N_LOCAL)), prec


def _flight_frames(vel: np.ndarray) -> np.ndarray:
    """(R, 3, 3) per-trajectory frames, columns: flight direction, the horizontal axis across it
    (topspin/backspin), and the third (sidespin); spin statistics pooled in these frames
    compare throws flying in different directions."""
    e1 = vel / np.maximum(np.linalg.norm(vel, axis=-1, keepdims=True), 1e-6)
    e2 = np.cross(np.array([0.0, 0.0, 1.0]), e1)
    small = np.linalg.norm(e2, axis=-1, keepdims=True) < 1e-3
    e2 = np.where(small, np.cross(np.array([1.0, 0.0, 0.0]), e1), e2)
    e2 = e2 / np.maximum(np.linalg.norm(e2, axis=-1, keepdims=True), 1e-9)
    e3 = np.cross(e1, e2)
    return np.stack([e1, e2, e3], axis=-1)


def _spin_axis_prior(problem: Problem, fitted_local: np.ndarray, rows_traj: np.ndarray, group: np.ndarray,
                     fold: np.ndarray):
    """Prior on the spin of the forecast fits, learnt from the other folds (empirical Bayes):
    the mean and covariance of the fitted spins of the trajectories of the other folds (their
    fits saw the bounce), in each throw's flight frame. Spin about the flight direction bends
    no flight (w x v = 0) yet sets the sideways kick of a bounce with friction, so a fit on the
    points before the bounce cannot see it; the other components are seen only through the
    Magnus curvature of a short flight. Where the early points determine a component well they
    dominate the prior; where they cannot, the forecast uses what the other throws showed."""
    spin = E.LOCAL_INDEX["spin0_radps"]
    vel = E.LOCAL_INDEX["vel0_mps"]
    frames_own = _flight_frames(problem.local_init[rows_traj][:, vel].astype(np.float64))   # before any fit
    frames_fit = _flight_frames(fitted_local[:, vel].astype(np.float64))
    comp = np.einsum("rij,ri->rj", frames_fit, fitted_local[:, spin].astype(np.float64))    # (R, 3)
    folds_rows = np.tile(fold, len(np.unique(group)))
    mean = np.zeros((len(rows_traj), E.N_LOCAL))
    prec = np.zeros((len(rows_traj), E.N_LOCAL, E.N_LOCAL))
    for g in np.unique(group):
        for k in np.unique(fold):
            train = (group == g) & (folds_rows != k)
            held = np.flatnonzero((group == g) & (folds_rows == k))
            if train.sum() < 2 or not len(held):
                continue
            m, p = _spin_prior(comp[train], frames_own[held], problem.seg.noise_floor_m)
            mean[held], prec[held] = m, p
    return mean, prec


def _spin_prior(comp: np.ndarray, frames: np.ndarray, floor: float):
    """Gaussian prior (mean (H, p), precision (H, p, p), in the fit's cost units) on the spins of
    trajectories with flight frames `frames` (H, 3, 3), from spins `comp` (T, 3) of others in
    their flight frames: their mean and covariance, + (1 rad/s)^2 so never a hard pin."""
    spin = E.LOCAL_INDEX["spin0_radps"]
    sl = np.arange(spin.start, spin.stop)
    h = len(frames)
    mean = np.zeros((h, E.N_LOCAL))
    prec = np.zeros((h, E.N_LOCAL, E.N_LOCAL))
    mu = comp.mean(0)
    cov = np.cov(comp.T) + np.eye(3) if len(comp) > 1 else np.eye(3) * 1e6
    info = np.linalg.inv(cov)
    mean[:, sl] = np.einsum("hij,j->hi", frames, mu)
    # The per-axis noise variance over the prior variance: the fit's cost is 0.5 |residual|^2.
    prec[np.ix_(np.arange(h), sl, sl)] = (floor ** 2 / 3.0) * np.einsum("hij,jk,hlk->hil", frames, info, frames)
    return mean, prec
