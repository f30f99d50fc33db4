"""Diagnose and extend: from the i-S2R ball, add the candidate effect that most lowers the held-out
and forecast error, while it does so significantly; stop at the noise floor or when nothing helps.

Held-out error: k-fold cross-validation over trajectories for the shared parameters.
Forecast error: a held-out trajectory's own quantities fitted on its part before the
first bounce, the rest (across the impact) predicted. All candidates, folds and
forecasts of a round are one batch of independent problems for `fit.Fitter`.
"""

from __future__ import annotations

import dataclasses
import math
import time

import jax
import numpy as np

from ttjax import ball
from ttjax.sysid import effects as E
from ttjax.sysid.fit import Fitter
from ttjax.sysid.io import Trajectories
from ttjax.ball.params import shell_inertia_factor
from ttjax.sysid.segment import Segmentation, at_net, bounce_friction, bounce_spin, bounce_velocities, masked_quadratic

# Spin starts from a bounce: the rolling estimate of the slip before it, and a sliding bounce's
# larger slip in the same direction (segment.bounce_spin).
BOUNCE_SLIP_SCALES = (1.0, 2.0, 4.0)


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Knobs of the search (CLI options); the defaults are what the reports were made with."""

    folds: int = 4
    search_trajectories: int = 32       # the selection runs on this many; final numbers on all
    screen_keep: int = 3                # candidates per round that get CV + forecast
    significance_z: float = 3.0         # paired test across trajectories
    confirm_z: float = 2.0              # nearly significant on the search subset: re-tested on all trajectories
    min_relative_gain: float = 0.03     # and at least this much lower held-out RMSE
    forecast_tolerance: float = 0.05    # and a forecast RMSE at most this much higher (or not significantly)
    equal_margin: float = 0.05          # "explain about equally": prefer the lower BIC
    floor_stop: float = 1.05            # stop when held-out RMSE <= this x noise floor
    unexplained_ratio: float = 1.3      # held-out above this x floor at the end: say so
    max_rounds: int = 8
    bounce_tilt_prior_rad: float = 0.01  # sd of the random-effect prior on bounce_scatter's tilts
    bounce_restitution_prior: float = 0.02  # and on its restitution changes
    bounce_spin_prior_radps: float = 30.0  # and on bounce_spin_scatter's spin changes
    drag_scatter_prior_per_m: float = 0.01  # and on drag_scatter's drag offsets (1/m)
    fit_dt_s: float = 0.016             # RK4 step of the fit (the bounce is found inside it)
    # Contacts resolved inside one fit step: None = 2 where the data show impacts at the net (a net
    # hit and the table bounce after it often fall in one 16 ms step; with one contact the ball then
    # lies dead on the table), else 1 (each fit iteration ~25 % cheaper).
    fit_contacts_per_step: int | None = None
    iterations_full: int = 40
    iterations_screen: int = 4          # all candidates, warm-started from the current optimum: a ranking
    iterations_select: int = 8          # the kept candidates, from their screened fits, before CV + forecast
    iterations_cv: int = 5              # warm-started from the full fit
    iterations_forecast: int = 20
    restart_ratio: float = 1.5          # final fit: trajectories above this x max(floor, median) get restarts
    restarts: int = 8                   # spin starts each, spread over the search's fitted spins
    seed: int = 0


@dataclasses.dataclass
class Problem:
    traj: Trajectories
    seg: Segmentation
    spec: E.ModelSpec
    fitter: Fitter
    fixed: ball.BallParams
    base_model: ball.BallModel
    base_params: ball.BallParams
    shared0: np.ndarray
    local_init: np.ndarray
    data: dict
    inlier: np.ndarray          # (N, L) float
    early: np.ndarray           # (N, L) float: before the first bounce
    late: np.ndarray            # (N, L) bool: after it
    forecast_ok: np.ndarray     # (N,)
    folds: np.ndarray           # (N,) fold of each trajectory
    lo: np.ndarray
    hi: np.ndarray
    local_lo: np.ndarray
    local_hi: np.ndarray
    # Each trajectory's state fitted on its points before the first bounce under the starting
    # model (NaN until a cold start computed it): the forecast fits start there.
    early_local: np.ndarray | None = None
    bounce_velocities: tuple[np.ndarray, np.ndarray] | None = None   # segment.bounce_velocities, once
    bounce_spin: np.ndarray | None = None


_FITTERS: dict = {}


def use_compilation_cache(path: str | None = None) -> str:
    """Keep the compiled fit kernels on disk between runs (a cold run compiles four or five of
    them: tens of seconds on 2 CPU cores). Where JAX already has a cache folder, that one is kept.
    Default: $TTJAX_JAX_CACHE or ~/.cache/ttjax/jax."""
    import os

    current = jax.config.jax_compilation_cache_dir
    if current:
        return current
    path = path or os.environ.get("TTJAX_JAX_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "ttjax", "jax")
    os.makedirs(path, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
    return path


def _fitter(spec: E.ModelSpec, fixed: ball.BallParams, n_trajectories: int) -> Fitter:
    """One compiled fitter per model structure and fixed constants (shared by every run in a process)."""
    # 16-row chunks: as fast per row as 64 on 2 CPU cores, and the few slow rows that are still
    # iterating (or a small set) pay for little padding.
    chunk = 16
    key = (spec, chunk, tuple(np.asarray(x).tobytes() for x in jax.tree.leaves(fixed)))
    if key not in _FITTERS:
        _FITTERS[key] = Fitter(E.make_residual(spec, fixed), E.N_SHARED, E.N_LOCAL, chunk_rows=chunk)
    return _FITTERS[key]


def initial_states(traj: Trajectories, seg: Segmentation) -> np.ndarray:
    """(N, p) starting per-trajectory quantities from a quadratic fit of the first flight."""
    first = seg.inlier & (seg.segment == 0)
    few = first.sum(1) < 6
    first = np.where(few[:, None], seg.inlier & (np.cumsum(seg.inlier, 1) <= 8), first)
    coef, _ = masked_quadratic(traj.t_s, traj.pos_m, first.astype(float))
    local = np.zeros((traj.n_trajectories, E.N_LOCAL), np.float32)
    local[:, E.LOCAL_INDEX["pos0_m"]] = coef[:, 0]
    local[:, E.LOCAL_INDEX["vel0_mps"]] = coef[:, 1]
    return local


# `ttjax sysid --fit-step-ms auto`: the finer step where the whole set at it costs no more than the
# 300 one-second throws of the speed bar cost at the coarse one (trajectory-seconds per step).
FIT_STEP_COARSE_S, FIT_STEP_FINE_S = 0.016, 0.008
FIT_STEP_FINE_BUDGET_S = 300 * 1.0 * FIT_STEP_FINE_S / FIT_STEP_COARSE_S


def auto_fit_step(traj: Trajectories) -> float:
    """The fit's step (s) for a data set: 8 ms where trajectories x their longest duration is at most
    FIT_STEP_FINE_BUDGET_S (150 trajectory-seconds), else 16 ms. A ball that grazes the net top or meets
    the table's edge takes a different path through a 16 ms step than through the 2 ms of the
    simulator or the camera; a simulated 40-throw set with friction, spin and a wind (one such throw
    606 mm off at its true state) was named friction, spin and a free Magnus strength at 16 ms
    (1.65x the noise floor) and friction, spin and the wind at 8 ms (0.98x)."""
    duration = float(np.nanmax(np.where(traj.valid, traj.t_s, np.nan)))
    return FIT_STEP_FINE_S if traj.n_trajectories * duration <= FIT_STEP_FINE_BUDGET_S else FIT_STEP_COARSE_S


def contacts_per_step(seg: Segmentation, config: LoopConfig) -> int:
    """Contacts the fit's ball step resolves (LoopConfig.fit_contacts_per_step; None: from the data)."""
    if config.fit_contacts_per_step is not None:
        return int(config.fit_contacts_per_step)
    return 2 if at_net(seg).any() else 1


def prepare(traj: Trajectories, seg: Segmentation, config: LoopConfig) -> Problem:
    base_model, base_params = ball.isr_model()
    _, gao_params = ball.gao_model()
    spec = E.superset_model(base_model, config.fit_dt_s, float(traj.t_s.max()) + config.fit_dt_s,
                            contacts_per_step(seg, config))
    # Magnus strength starts at the Gao preset: with a free spin only k_M w shows in flight (the
    # magnus_strength candidate frees it where bounces pin the spin itself).
    shared0, fixed = E.base_vectors(base_params, float(gao_params.magnus_km))
    fitter = _fitter(spec, fixed, traj.n_trajectories)
    inlier = seg.inlier.astype(np.float32)
    t_cut = seg.first_table_impact_t_s()
    duration = np.where(traj.valid, traj.t_s, 0).max(1)
    t_cut = np.where(np.isfinite(t_cut), t_cut, 0.6 * duration)
    early = seg.inlier & (traj.t_s < t_cut[:, None])
    late = seg.inlier & (traj.t_s > t_cut[:, None])
    forecast_ok = (early.sum(1) >= 8) & (late.sum(1) >= 3)
    rng = np.random.default_rng(config.seed)
    folds = rng.permutation(traj.n_trajectories) % config.folds
    lo, hi, llo, lhi = E.bounds()
    # Host arrays: the fitter selects and pads rows on the host, its chunk kernels see fixed shapes.
    data = {"t_s": np.asarray(traj.t_s, np.float32), "pos_m": np.asarray(traj.pos_m, np.float32)}
    return Problem(traj, seg, spec, fitter, fixed, base_model, base_params, shared0, initial_states(traj, seg),
                   data, inlier, early.astype(np.float32), late, forecast_ok, folds, lo, hi, llo, lhi)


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
    scatter = np.any(fl & ~fl_law, axis=1)             # (sets,): which sets have a second stage
    if warm is None:
        # Cold start in two stages: each trajectory's own state from its flight before the first
        # bounce (an easy, bounce-free problem), then everything; a guess that puts the simulated
        # bounce in the wrong place otherwise costs many damped iterations.
        early = problem.fitter.fit(problem.shared0, problem.local_init[idx], {k: v[idx] for k, v in problem.data.items()},
                                   np.zeros(E.N_SHARED, bool), E.free_masks(())[1], np.zeros(len(idx)),
                                   problem.early[idx], problem.seg.noise_floor_m, max_iterations=config.iterations_forecast,
                                   local_lo=problem.local_lo, local_hi=problem.local_hi)
        warm = [(problem.shared0, early.local) for _ in effect_sets]
        if problem.early_local is None:
            problem.early_local = np.full_like(problem.local_init, np.nan)
        problem.early_local[idx] = early.local
    rows_traj = np.tile(idx, c_sets)
    group = np.repeat(np.arange(c_sets), n)
    data = {k: v[rows_traj] for k, v in problem.data.items()}
    inl = problem.inlier[rows_traj]
    f = problem.fitter
    kw = dict(lo=problem.lo, hi=problem.hi, local_lo=problem.local_lo, local_hi=problem.local_hi)
    start_local = np.concatenate([w[1] for w in warm])
    start_local = np.where((fl & ~fl_law)[group], 0.0, start_local)     # the laws see no scatter
    law = f.fit(np.stack([w[0] for w in warm]), start_local, data, fs, fl_law,
                np.ones(len(rows_traj)), inl, problem.seg.noise_floor_m, group=group,
                max_iterations=0 if fixed_laws else iterations or config.iterations_full, **kw)
    full = law
    scatter_prior = _scatter_prior(fl[group], problem.seg.noise_floor_m, config)    # None without a scatter
    if scatter.any():
        rows = scatter[group]
        sub = {k: v[rows] for k, v in data.items()}
        # ... from the laws' own quantities (the scatter at 0: where the laws moved, a scatter fitted
        # before is a worse start than none), or, in a round that keeps the laws as they are, from the
        # current fit's own quantities with its scatter (`second_warm`).
        second_start = (law.local if second_warm is None else np.concatenate(second_warm))[rows]
        second = f.fit(law.shared[group][rows], second_start, sub, np.zeros(E.N_SHARED, bool), fl[group][rows],
                       np.zeros(int(rows.sum())), inl[rows], problem.seg.noise_floor_m,
                       group=np.arange(int(rows.sum())), max_iterations=iterations or config.iterations_full,
                       local_prior=(scatter_prior[0][rows], scatter_prior[1][rows]), **kw)
        local, local_sd, cost = law.local.copy(), law.local_sd.copy(), law.cost.copy()
        local[rows], local_sd[rows], cost[rows] = second.local, second.local_sd, second.cost
        full = dataclasses.replace(law, local=local, local_sd=local_sd, cost=cost)
    sse, cnt = _sse(problem, rows_traj, full.shared[group], full.local, inl)
    out = []
    for c, s in enumerate(effect_sets):
        sl = slice(c * n, (c + 1) * n)
        out.append(Evaluation(s, full.shared[c], full.shared_cov[c], full.local[sl], full.local_sd[sl],
                              sse[sl], cnt[sl], n_params=E.n_parameters(s, n),
                              nonfinite=int((~np.isfinite(full.cost[sl])).sum()),
                              law_local=law.local[sl] if scatter[c] else None))
    if not cross_validate:
        return out

    k_folds = config.folds
    fold = problem.folds[idx]
    fold_rows = np.tile(fold, c_sets)
    # Cross-validation: problem (set c, fold k) estimates theta on the other folds (one
    # Gauss-Newton step of that problem from the all-trajectory optimum: the influence of fold k
    # taken out), then fits the held-out trajectories' own quantities given it.
    theta_cv = f.fold_shared(law.shared, law.local, data, fs, fl_law, inl, problem.seg.noise_floor_m, group,
                             fold_rows, k_folds, lo=problem.lo, hi=problem.hi)
    group_fc = group * k_folds + fold_rows
    theta_fc = theta_cv[group_fc]
    frozen = np.zeros((len(theta_cv), E.N_SHARED), bool)
    fl_cv = np.repeat(fl, k_folds, 0)
    cv = f.fit(theta_cv, full.local, data, frozen, fl_cv, np.zeros(len(rows_traj)), inl,
               problem.seg.noise_floor_m, group=group_fc, max_iterations=config.iterations_cv,
               uncertainties=False, local_prior=scatter_prior, **kw)
    sse_cv, _ = _sse(problem, rows_traj, theta_fc, cv.local, inl)

    # Forecast: each trajectory with the theta of the fold that held it out, its own
    # quantities fitted from scratch on the points before its first bounce only.
    # They start from the trajectory's early-flight fit under the starting model where there is
    # one (it saw the same early points only), spin at the prior's mean.
    prior = _spin_axis_prior(problem, law.local, rows_traj, group, fold)
    start = problem.local_init[rows_traj].copy()
    if problem.early_local is not None:
        known = np.all(np.isfinite(problem.early_local[rows_traj]), axis=1)
        start[known] = problem.early_local[rows_traj][known]
    spin = E.LOCAL_INDEX["spin0_radps"]
    start[:, spin] = np.where(fl[group][:, spin], prior[0][:, spin], 0.0)
    # A scatter of the bounce (bounce_scatter's normal tilt) is not known before the bounce: it stays at
    # the laws' own 0 (the starts hold no tilt, and it is not freed even where the fit's bounce comes
    # before the data's), so a set's forecast is its laws'.
    fc = f.fit(theta_cv, start, data, frozen, np.repeat(fl_law, k_folds, 0), np.zeros(len(rows_traj)),
               problem.early[rows_traj], problem.seg.noise_floor_m, group=group_fc,
               max_iterations=config.iterations_forecast, uncertainties=False, local_prior=prior, **kw)
    late = (problem.late[rows_traj] & problem.forecast_ok[rows_traj][:, None]).astype(np.float32)
    sse_fc, cnt_fc = _sse(problem, rows_traj, theta_fc, fc.local, late)
    for c, ev in enumerate(out):
        sl = slice(c * n, (c + 1) * n)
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


def _own_quantities(problem: Problem, config: LoopConfig, current: Evaluation, start_local: np.ndarray,
                    idx: np.ndarray, log=print) -> np.ndarray:
    """Each trajectory's own quantities (initial state, latents) under the search's shared values,
    as the warm start of the final joint fit: a cold joint start with free latents stalls far from
    the optimum, and one poorly started trajectory is a local minimum the joint fit keeps.
    With a free spin: first the flight before the bounce under a prior learnt from the search's
    fitted spins, then all points; trajectories still well above the noise floor are restarted
    from spins spread over the search's population and from their own bounce's reading of the
    spin (multi-start, _spin_multistart) and keep the best fit."""
    f = problem.fitter
    n_all = problem.traj.n_trajectories
    floor = problem.seg.noise_floor_m
    # The laws' own quantities (an explanation of last resort is fitted by `evaluate`, given them).
    fs, fl = E.free_masks(E.law_effects(current.effects))
    cur_local = _warm(current)[1]
    frozen = np.zeros(E.N_SHARED, bool)
    kw = dict(local_lo=problem.local_lo, local_hi=problem.local_hi, uncertainties=False)
    spin = E.LOCAL_INDEX["spin0_radps"]
    vel = E.LOCAL_INDEX["vel0_mps"]
    spin_free = bool(fl[spin].any())
    local = np.asarray(start_local, np.float32).copy()
    comp = None
    if spin_free:
        comp = np.einsum("rij,ri->rj", _flight_frames(cur_local[:, vel].astype(np.float64)),
                         cur_local[:, spin].astype(np.float64))
        frames = _flight_frames(local[:, vel].astype(np.float64))
        prior = _spin_prior(comp, frames, floor)
        early = f.fit(current.shared, local, problem.data, frozen, fl, np.zeros(n_all), problem.early, floor,
                      max_iterations=config.iterations_forecast, local_prior=prior, **kw)
        local = early.local
    own = f.fit(current.shared, local, problem.data, frozen, fl, np.zeros(n_all), problem.inlier, floor,
                max_iterations=config.iterations_full, **kw)
    local = own.local.copy()
    cost = _robust(problem, np.arange(n_all), current.shared, local)
    # The search's own fits of its trajectories are starts too (its shared values are these).
    c_srch = _robust(problem, idx, current.shared, cur_local)
    better = c_srch < cost[idx]
    local[idx[better]], cost[idx[better]] = cur_local[better], c_srch[better]
    sse, cnt = _sse(problem, np.arange(n_all), np.broadcast_to(current.shared, (n_all, E.N_SHARED)), local,
                    problem.inlier)
    per = np.sqrt(sse / np.maximum(cnt, 1))
    # Restart the trajectories far off both the floor and what the others reach (a fit that
    # stopped in another basin), not the model's general shortfall.
    bad = np.flatnonzero(per > config.restart_ratio * max(floor, float(np.median(per))))
    if spin_free and len(bad):
        # Starts: spins spread over the search's population (in each trajectory's flight frame)
        # and, where the bounce feels the spin, the trajectory's own bounce reading of it.
        frames = _flight_frames(local[bad][:, vel].astype(np.float64))
        spread = _spread(comp, config.restarts) if len(comp) >= 2 else np.zeros((0, 3))
        starts = np.einsum("rij,kj->rki", frames, spread)
        if _spin_meets_bounce(current.effects):
            starts = np.concatenate([starts, _bounce_starts(problem, bad)], axis=1)
        before = cost[bad].copy()
        local[bad], cost[bad] = _spin_multistart(problem, config, current.shared, local[bad], bad, starts, fl)
        sse2, _ = _sse(problem, bad, np.broadcast_to(current.shared, (len(bad), E.N_SHARED)), local[bad],
                       problem.inlier[bad])
        log(f"[sysid] {len(bad)} trajectories above {config.restart_ratio:g}x max(noise floor, median) under the search's "
            f"shared values: {starts.shape[1]} spin restarts each, {int((cost[bad] < before).sum())} improved; their RMS "
            f"{np.sqrt(sse[bad].sum() / cnt[bad].sum()) * 1e3:.1f} -> {np.sqrt(sse2.sum() / cnt[bad].sum()) * 1e3:.1f} mm")
    return local


def _spin_meets_bounce(effects: tuple[str, ...]) -> bool:
    """A free per-trajectory spin that the table bounce couples to (friction): its reading from
    the bounce is then a start worth trying."""
    slots = {slot for name in effects for slot in E.EFFECTS[name].slots}
    return "spin0_radps" in slots and "table_friction" in slots


def _bounce_starts(problem: Problem, rows: np.ndarray) -> np.ndarray:
    """(R, K, 3) spin starts read off each trajectory's first table bounce (rolling, and sliding
    with 2x and 4x the rolling slip; segment.bounce_spin), NaN where it has none."""
    if problem.bounce_spin is None:
        problem.bounce_spin = bounce_spin(problem.traj, problem.seg, float(problem.base_params.radius_m),
                                          shell_inertia_factor(), BOUNCE_SLIP_SCALES, _bounce_velocities(problem))
    return problem.bounce_spin[rows]


def _bounce_velocities(problem: Problem) -> tuple[np.ndarray, np.ndarray]:
    if problem.bounce_velocities is None:
        problem.bounce_velocities = bounce_velocities(problem.traj, problem.seg)
    return problem.bounce_velocities


def _spin_multistart(problem: Problem, config: LoopConfig, shared: np.ndarray, local: np.ndarray, rows: np.ndarray,
                     starts: np.ndarray, free_local: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each trajectory of `rows` fitted from several spin starts under fixed shared values; the best
    (robust cost) of them and of `local` (its current fit) is kept. starts (R, K, 3) world-frame
    rad/s, NaN entries skipped. A start is first refitted on the flight before the bounce with its
    spin held (the initial state of a fit with another spin is off; straight into the full fit it
    lands the bounce elsewhere and stops in that basin), then with everything free on all points.
    Returns (local (R, p), robust cost (R,))."""
    f = problem.fitter
    floor = problem.seg.noise_floor_m
    spin = E.LOCAL_INDEX["spin0_radps"]
    cost = _robust(problem, rows, shared, local)
    r_idx, k_idx = np.nonzero(np.all(np.isfinite(starts), axis=-1))
    if not len(r_idx):
        return local, cost
    trial = local[r_idx].astype(np.float32).copy()
    trial[:, spin] = starts[r_idx, k_idx]
    traj_rows = rows[r_idx]
    data = {k: v[traj_rows] for k, v in problem.data.items()}
    frozen = np.zeros(E.N_SHARED, bool)
    kw = dict(local_lo=problem.local_lo, local_hi=problem.local_hi, uncertainties=False)
    held = f.fit(shared, trial, data, frozen, E.free_masks(())[1], np.zeros(len(r_idx)), problem.early[traj_rows],
                 floor, max_iterations=config.iterations_forecast, **kw)
    full = f.fit(shared, held.local, data, frozen, free_local, np.zeros(len(r_idx)), problem.inlier[traj_rows], floor,
                 max_iterations=config.iterations_full, **kw)
    c = _robust(problem, traj_rows, shared, full.local)
    order = np.lexsort((c, r_idx))                  # by row, then by cost: each row's best start first
    first = order[np.r_[True, r_idx[order][1:] != r_idx[order][:-1]]]
    won = first[c[first] < cost[r_idx[first]]]
    best_local, best_cost = local.copy(), cost.copy()
    best_local[r_idx[won]], best_cost[r_idx[won]] = full.local[won], c[won]
    return best_local, best_cost


def _robust(problem: Problem, rows: np.ndarray, shared: np.ndarray, local: np.ndarray) -> np.ndarray:
    """(R,) Huber cost of the inliers at the noise-floor scale: fits started differently (each with
    its own adaptive scale) compared on one measure; inf where the physics went non-finite."""
    from ttjax.sysid.fit import HUBER_SCALE
    data = {k: v[rows] for k, v in problem.data.items()}
    r = problem.fitter.residuals(np.broadcast_to(shared, (len(rows), E.N_SHARED)), local, data)
    d = np.sqrt(np.sum(r.astype(np.float64) ** 2, -1))
    c = HUBER_SCALE * problem.seg.noise_floor_m
    m = problem.inlier[rows] > 0
    with np.errstate(invalid="ignore"):
        h = np.where(d <= c, 0.5 * d ** 2, c * d - 0.5 * c ** 2)
    bad = np.any(m & ~np.isfinite(d), axis=1)
    return np.where(bad, np.inf, np.where(m & np.isfinite(d), h, 0.0).sum(1))


def _spread(points: np.ndarray, k: int) -> np.ndarray:
    """k of `points` spread over their cloud: farthest-point sampling from the one nearest the mean."""
    k = min(k, len(points))
    scale = points.std(0) + 1e-9
    x = points / scale
    chosen = [int(np.argmin(np.linalg.norm(x - x.mean(0), axis=1)))]
    dist = np.linalg.norm(x - x[chosen[0]], axis=1)
    while len(chosen) < k:
        nxt = int(np.argmax(dist))
        chosen.append(nxt)
        dist = np.minimum(dist, np.linalg.norm(x - x[nxt], axis=1))
    return points[chosen]


def _paired(base_sse: np.ndarray, new_sse: np.ndarray, count: np.ndarray, floor: float) -> tuple[float, float]:
    """Paired comparison over trajectories: z of the mean per-trajectory log ratio of mean
    squared errors (each trajectory counts once, whatever its scale; errors below a tenth of the
    noise floor count as that), and the relative cut of the pooled RMSE."""
    ok = count > 0
    if ok.sum() < 2:
        return 0.0, 0.0
    eps = (0.1 * floor) ** 2
    d = np.log(base_sse[ok] / count[ok] + eps) - np.log(new_sse[ok] / count[ok] + eps)
    z = float(d.mean() / (d.std(ddof=1) / math.sqrt(len(d)) + 1e-30))
    gain = 1.0 - math.sqrt(new_sse[ok].sum() / max(base_sse[ok].sum(), 1e-30))
    return z, float(gain)


def _compare(base: Evaluation, ev: Evaluation, floor: float) -> tuple[float, float, float, float]:
    """(z, gain) of the held-out and then of the forecast errors of `ev` against `base` (_paired)."""
    z, gain = _paired(base.holdout_sse, ev.holdout_sse, base.count, floor)
    z_fc, gain_fc = _paired(base.forecast_sse, ev.forecast_sse, base.forecast_count, floor)
    return z, gain, z_fc, gain_fc


def _passes(z: float, gain: float, z_fc: float, gain_fc: float, config: LoopConfig, z_bar: float | None = None) -> bool:
    """A candidate's acceptance rule: the held-out error falls significantly (paired z above the
    bar, relative gain above the minimum), and the forecast (which per-trajectory freedom cannot
    game: it sees only the flight before the bounce) is not worse beyond the tolerance, or not
    significantly so. Or the other way round: the forecast, a held-out error too and the one a robot
    lives by, falls significantly and the cross-validated error is not worse beyond the same tolerance,
    or not significantly so. (A law whose gain a per-trajectory scatter hides in the cross-validated fit
    still shows in the forecast, which the scatter does not enter: on the MPI throws, once drag_scatter
    gave each throw its own drag, the backward check took spin_drag out for a held-out gain of -0.2 %
    and the forecast went from 49 to 71 mm.)"""
    bar = config.significance_z if z_bar is None else z_bar
    forecast_not_worse = gain_fc >= -config.forecast_tolerance or z_fc > -1.0
    holdout_not_worse = gain >= -config.forecast_tolerance or z > -1.0
    return ((z > bar and gain > config.min_relative_gain and forecast_not_worse)
            or (z_fc > bar and gain_fc > config.min_relative_gain and holdout_not_worse))


# A sensing effect fitted within this fraction of its range from a bound is a stand-in: no frame,
# scale or clock of a working rig is off by the most the library allows (on the MPI launcher data
# sensor_strain went to a 5 % along-table stretch, its bound, in place of a flight the model
# cannot fly). Bounds of flight and contact laws are physical limits (restitution <= 1) and a
# value there can be the answer, so the rule is for sensing effects alone.
AT_BOUND = 0.02


def _at_bound(problem: Problem, ev: Evaluation, effect: str) -> bool:
    e = E.EFFECTS[effect]
    if e.kind != "sensing":
        return False
    for slot in e.slots:
        sl = E.SHARED_INDEX.get(slot)
        if sl is not None:
            v, lo, hi = ev.shared[sl], problem.lo[sl], problem.hi[sl]
            tol = AT_BOUND * (hi - lo)
            if np.any((v - lo < tol) | (hi - v < tol)):
                return True
    return False


def _simplest(scored: list, config: LoopConfig):
    """Of scored candidates (index, Evaluation, z, gain, ...), the simplest of those that explain
    about as well as the best (held-out gain within `equal_margin`): the lowest BIC, which favours
    a few shared parameters over per-trajectory freedom."""
    best_gain = max(s[3] for s in scored)
    near = [s for s in scored if s[3] >= best_gain - config.equal_margin * max(best_gain, 1e-9) - config.equal_margin * 0.2]
    return min(near, key=lambda s: s[1].bic)


def _candidates(current: tuple[str, ...]) -> list[str]:
    """Effects not yet in, whose requirements are in and which free something new (spin_drag
    frees drag_coefficient's Kd, restitution_speed table_restitution's e0)."""
    free = {slot for name in current for slot in E.EFFECTS[name].slots}
    return [e.name for e in E.LIBRARY if e.name not in current and all(r in current for r in e.requires)
            and not set(e.slots) <= free]


PRUNE_SCREEN = 1.2      # a simpler set this much worse in-sample (screened) is not cross-validated


def _reduced_sets(effects: tuple[str, ...]) -> list[tuple[str, str, tuple[str, ...]]]:
    """(how, effect, set) of the sets one step simpler than `effects`: each effect dropped (with the
    effects that need it), and each effect that nests a simpler library effect (restitution_speed
    holds table_restitution's e0, spin_drag drag_coefficient's Kd) replaced by that one."""
    out = []
    for e in effects:
        drop = {e}
        while True:
            more = {d for d in effects if d not in drop and drop & set(E.EFFECTS[d].requires)}
            if not more:
                break
            drop |= more
        kept = tuple(x for x in effects if x not in drop)
        out.append(("without", e, kept))
        for s in E.LIBRARY:
            if (s.name not in effects and set(s.slots) < set(E.EFFECTS[e].slots)
                    and all(r in kept for r in s.requires)):
                out.append((f"{s.name} instead of", e, tuple(s.name if x == e else x for x in effects
                                                                  if x not in drop or x == e)))
    return out


def _reset_warm(problem: Problem, effects: tuple[str, ...], shared: np.ndarray, local: np.ndarray,
                idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A warm start for `effects` from another set's fit: the parameters this set does not free go
    back to the starting model's values (a dropped wind blows no more, a dropped spin spins no more)."""
    fs, fl = E.free_masks(effects)
    return (np.where(fs, shared, problem.shared0).astype(np.float32),
            np.where(fl, local, problem.local_init[idx]).astype(np.float32))


def _check_record(effect: str, round_no: int, check: str, reduced: tuple[str, ...], ev: Evaluation,
                  base: Evaluation | None, removed: bool, scores: tuple | None = None) -> dict:
    """A step of the backward checks: `check` says which simpler set (`reduced`, fitted as `ev`) the
    effect was held against; `scores` (z, gain, z_fc, gain_fc) where it was cross-validated."""
    rec = {"effect": effect, "round": round_no, "kind": E.EFFECTS[effect].kind, "check": check, "set": list(reduced),
           "holdout_rmse_m": ev.holdout_rmse, "forecast_rmse_m": ev.forecast_rmse, "rmse_m": ev.rmse,
           "accepted": False, "removed": bool(removed)}
    if scores is None:
        rec["screened_out"] = True
    else:
        rec.update(n_params=ev.n_params, delta_bic=ev.bic - base.bic, paired_z=scores[0], relative_gain=scores[1],
                   forecast_paired_z=scores[2], forecast_relative_gain=scores[3])
    return rec


def _mark_removed(steps: list[dict], gone: set[str], round_no: int) -> None:
    """The forward steps that accepted the effects a backward check took out say in which round."""
    for rec in steps:
        if rec.get("accepted") and rec["effect"] in gone:
            rec["removed_in_round"] = round_no


def _confirmed_on_all(steps: list[dict], effects: tuple[str, ...]) -> set[str]:
    """The effects of `effects` whose latest forward step took them on every trajectory's evidence
    (near significance on the search subset, significant on all): the subset lacked the power to
    judge them, so it may not take them out again either; their backward check is on all trajectories
    (_recheck_on_all). (bounce_spin_scatter on the MPI throws: on the subset gain 5 %, z 2.7; on all
    90 gain 4.9 %, z 8.1; then the subset's backward check took it out by the held-out gain bar, 2.8 %.)"""
    latest = {s["effect"]: s for s in steps if s.get("accepted") and s["effect"] in effects}
    return {e for e, s in latest.items() if s.get("on_all_trajectories", {}).get("significant")}


def _drops(effects: tuple[str, ...], reduced: tuple[str, str, tuple[str, ...]]) -> set[str]:
    """The effects of `effects` that a simpler set of _reduced_sets takes out or replaces."""
    return (set(effects) - set(reduced[2])) | {reduced[1]}


def _prune(problem: Problem, config: LoopConfig, current: Evaluation, idx: np.ndarray, round_no: int,
           steps: list[dict], log=print) -> tuple[Evaluation, list[str]]:
    """Backward check once the forward search has stopped: an effect accepted early can be a
    compensation for one found later (restitution_speed's slope standing in for a wind), so every
    accepted effect must still earn its place given the others. Each set one step simpler
    (_reduced_sets) is fitted and scored against the current set, which is refitted alongside from
    its own optimum so both are converged alike; where the current set no longer passes the
    acceptance rule against a simpler one (even at the lenient confirm_z bar) and the simpler one has
    the lower BIC, the simpler one is taken (the lowest BIC of such), and the check repeats.
    A simpler set that would take out an effect accepted on all trajectories' evidence
    (_confirmed_on_all) is screened here but not judged: where the screen leaves it close, the
    effect it holds out goes into the list returned beside the set, for the check on all trajectories."""
    floor = problem.seg.noise_floor_m
    deferred: list[str] = []
    for _ in range(2 * len(current.effects) + 1):    # each pass that goes on takes a set of lower BIC
        reduced = _reduced_sets(current.effects)
        if not reduced:
            break
        confirmed = _confirmed_on_all(steps, current.effects)
        t_p = time.perf_counter()
        warm = [_reset_warm(problem, r[2], *_warm(current), idx) for r in reduced]
        # A screen first: a simpler set whose in-sample error stays well above the current one's
        # (by PRUNE_SCREEN) leaves the effect its place without cross-validating it.
        screened = evaluate(problem, [r[2] for r in reduced], idx, config, warm=warm, cross_validate=False,
                            iterations=config.iterations_screen)
        close = [k for k, ev in enumerate(screened) if ev.rmse < PRUNE_SCREEN * current.rmse]
        for k, ev in enumerate(screened):
            if k not in close:
                steps.append(_check_record(reduced[k][1], round_no, f"{reduced[k][0]} {reduced[k][1]}",
                                           reduced[k][2], ev, None, False))
                log(f"[sysid] check: {reduced[k][0]} {reduced[k][1]}: in-sample {ev.rmse * 1e3:.1f} mm against "
                    f"{current.rmse * 1e3:.1f} mm: stays")
        for k in list(close):
            held = _drops(current.effects, reduced[k]) & confirmed
            if not held:
                continue
            close.remove(k)
            if reduced[k][1] not in deferred:
                deferred.append(reduced[k][1])
            log(f"[sysid] check: {reduced[k][0]} {reduced[k][1]}: in-sample {screened[k].rmse * 1e3:.1f} mm against "
                f"{current.rmse * 1e3:.1f} mm; it takes out {', '.join(sorted(held))}, accepted on all trajectories: "
                f"checked on all of them")
        if not close:
            log(f"[sysid] check of {len(reduced)} simpler sets: each effect stays [{time.perf_counter() - t_p:.0f} s]")
            break
        reduced = [reduced[k] for k in close]
        sets = [current.effects] + [r[2] for r in reduced]
        evs = evaluate(problem, sets, idx, config, warm=[_warm(current)] + [
            _warm(screened[k]) for k in close], iterations=config.iterations_full)
        now, simpler = evs[0], evs[1:]
        weaker = []
        for (how, effect, st), ev in zip(reduced, simpler):
            z, gain, z_fc, gain_fc = _compare(ev, now, floor)
            earns = _passes(z, gain, z_fc, gain_fc, config, z_bar=config.confirm_z)
            replace = not earns and ev.bic < now.bic
            steps.append(_check_record(effect, round_no, f"{how} {effect}", st, ev, now, replace,
                                       (z, gain, z_fc, gain_fc)))
            log(f"[sysid] check: {how} {effect}: held-out {ev.holdout_rmse:.4f} (current {now.holdout_rmse:.4f}), "
                f"forecast {ev.forecast_rmse:.4f} ({now.forecast_rmse:.4f}); {effect} gain {gain:+.3f} z {z:.1f} "
                f"BIC of the current set {now.bic - ev.bic:+.0f}{'  <- simpler set taken' if replace else ''}")
            if replace:
                weaker.append((ev, len(steps) - 1))
        log(f"[sysid] check of {len(reduced)} simpler sets [{time.perf_counter() - t_p:.0f} s]")
        if not weaker:
            return now, [e for e in deferred if e in now.effects]
        previous = current.effects
        current, k = min(weaker, key=lambda w: w[0].bic)
        for _, kk in weaker:
            steps[kk]["removed"] = kk == k
        _mark_removed(steps, set(previous) - set(current.effects), round_no)
        round_no += 1
    return current, [e for e in deferred if e in current.effects]


RECHECK_Z = 2.0         # effects accepted on the search subset below this x significance_z are re-tested on all


RECHECK_FAILED_FIT = 2.0      # _recheck_on_all: a reduced set this many times worse held-out is a failed fit


def _recheck_on_all(problem: Problem, config: LoopConfig, current: Evaluation, all_current: Evaluation,
                    weak: list[str], round_no: int, steps: list[dict], log=print) -> tuple[Evaluation, Evaluation]:
    """Each effect in `weak` against the set without it (and what needs it), on every trajectory:
    where it no longer passes the acceptance rule there, it goes. Returns (current, all_current)."""
    floor = problem.seg.noise_floor_m
    all_idx = np.arange(problem.traj.n_trajectories)
    for effect in weak:
        if effect not in all_current.effects:
            continue
        how, _, reduced = next(r for r in _reduced_sets(all_current.effects) if r[0] == "without" and r[1] == effect)
        t_r = time.perf_counter()
        ev = evaluate(problem, [reduced], all_idx, config,
                      warm=[_reset_warm(problem, reduced, *_warm(all_current), all_idx)])[0]
        z, gain, z_fc, gain_fc = _compare(ev, all_current, floor)
        # A compensation buys a little held-out error with its forecast; a set that fits its trajectories
        # more than twice as badly without the effect is a fit that failed (or an effect the data need),
        # not evidence against it: the effect stays.
        drop = not _passes(z, gain, z_fc, gain_fc, config) and ev.holdout_rmse < RECHECK_FAILED_FIT * all_current.holdout_rmse
        steps.append(_check_record(effect, round_no, f"{how} {effect} on all {len(all_idx)}", reduced, ev,
                                   all_current, drop, (z, gain, z_fc, gain_fc)))
        log(f"[sysid] check on all {len(all_idx)}: {how} {effect}: held-out {ev.holdout_rmse:.4f} (current "
            f"{all_current.holdout_rmse:.4f}), forecast {ev.forecast_rmse:.4f} ({all_current.forecast_rmse:.4f}); "
            f"{effect} gain {gain:+.3f} z {z:.1f}, forecast gain {gain_fc:+.3f} z {z_fc:.1f}"
            f"{'  <- removed' if drop else ''} [{time.perf_counter() - t_r:.0f} s]")
        if drop:
            _mark_removed(steps, set(all_current.effects) - set(reduced), round_no)
            all_current = current = ev
    return current, all_current


def _step_record(ev: Evaluation, base: Evaluation, round_no: int, effect: str, accepted: bool, **extra) -> dict:
    rec = {"effect": effect, "holdout_rmse_m": ev.holdout_rmse, "forecast_rmse_m": ev.forecast_rmse,
           "accepted": accepted, "round": round_no, "kind": E.EFFECTS[effect].kind, "rmse_m": ev.rmse,
           "n_params": ev.n_params, "delta_bic": ev.bic - base.bic}
    rec.update(extra)
    return rec


def search(problem: Problem, config: LoopConfig, log=print, _resume: dict | None = None) -> dict:
    """Greedy forward selection; returns baseline/final evaluations on all trajectories and the steps.
    Where the final fit on every trajectory takes a sensing effect to a bound of its range
    (_at_bound: a stand-in), the search goes on again from the round that accepted it, without it."""
    n_all = problem.traj.n_trajectories
    rng = np.random.default_rng(config.seed + 1)
    idx = np.sort(rng.choice(n_all, min(n_all, config.search_trajectories), replace=False))
    floor = problem.seg.noise_floor_m
    t0 = time.perf_counter()
    if _resume is None:
        current = evaluate(problem, [()], idx, config)[0]
        log(f"[sysid] baseline on {len(idx)} trajectories: rmse {current.rmse:.4f} m, held-out "
            f"{current.holdout_rmse:.4f} m, forecast {current.forecast_rmse:.4f} m (noise floor {floor:.4f} m) "
            f"[{time.perf_counter() - t0:.0f} s]")
        baseline_search, steps, first_round, banned, all_base = current, [], 1, (), None
    else:
        current, baseline_search, steps = _resume["current"], _resume["baseline_search"], _resume["steps"]
        first_round, banned, all_base = _resume["round"], _resume["banned"], _resume["all_base"]
    history = {}                    # round -> (the set it started from, the steps before it)
    all_current = None              # the current set on every trajectory, once a test needs it

    def on_all(current: Evaluation) -> None:
        """Fit all_base and all_current (the `current` set) on every trajectory where not done yet."""
        nonlocal all_base, all_current
        if all_base is None:
            all_base = evaluate(problem, [()], np.arange(n_all), config)[0]
        if all_current is None or all_current.effects != current.effects:
            all_current = _on_all(problem, config, current, all_base.local, idx, log)

    last_resort = False             # this round screens the explanations of last resort alone
    extra_rounds = 0                # rounds past max_rounds: each last-resort round, and the laws' round after it

    def go_on_to_last_resort(why: str) -> bool:
        """At a stop: whether a round of last-resort candidates (Effect.last_resort) comes next."""
        nonlocal last_resort, extra_rounds
        left = [n for n in _candidates(current.effects) if n not in banned and E.EFFECTS[n].last_resort]
        if last_resort or not left:
            return False
        last_resort = True
        extra_rounds += 2
        log(f"[sysid] round {round_no}: {why}; next, the explanations of last resort ({', '.join(left)}): "
            f"a scatter of each event that no law carries")
        return True

    round_no = first_round - 1
    while True:
        # Past max_rounds (and the rounds last-resort work added): the explanations of last resort left
        # still get their round, and the laws one more after each one taken.
        if round_no >= config.max_rounds + extra_rounds and (
                current.holdout_rmse <= config.floor_stop * floor
                or not go_on_to_last_resort(f"the search's {config.max_rounds} rounds are used")):
            break
        round_no += 1
        history[round_no] = (current, list(steps))
        if current.holdout_rmse <= config.floor_stop * floor:
            log(f"[sysid] at the noise floor: stop")
            break
        names = [n for n in _candidates(current.effects) if n not in banned and E.EFFECTS[n].last_resort == last_resort]
        if not names:
            if go_on_to_last_resort("no candidate left"):
                continue
            break
        sets = [current.effects + (name,) for name in names]
        warm = [_warm(current)] * len(sets)
        frees_spin = [i for i, st in enumerate(sets) if _spin_meets_bounce(st) and not _spin_meets_bounce(current.effects)]
        if frees_spin:
            # A free spin that the bounce now feels (friction) starts from the current fit and from
            # each bounce's reading of it; each trajectory's best start (given the current shared
            # values) goes on.
            t_ms = time.perf_counter()
            shared_ms = current.shared.copy()
            mu = E.SHARED_INDEX["table_friction"]
            if not E.free_masks(current.effects)[0][mu].any():
                # Friction joins now: the starts are fitted under the friction the bounces read.
                shared_ms[mu] = np.clip(np.nan_to_num(bounce_friction(problem.traj, problem.seg,
                                                                     velocities=_bounce_velocities(problem))), 0.05, 1.0)
            # Zero spin is a start too: trajectories without a reading (no clean bounce) and ones
            # whose current spin the new friction no longer fits.
            starts = np.concatenate([_bounce_starts(problem, idx), np.zeros((len(idx), 1, 3))], axis=1)
            local_ms, _ = _spin_multistart(problem, config, shared_ms, current.local, idx, starts,
                                           E.free_masks(sets[frees_spin[0]])[1])
            spin = E.LOCAL_INDEX["spin0_radps"]
            moved = int(np.any(local_ms[:, spin] != current.local[:, spin], axis=1).sum())
            log(f"[sysid] round {round_no}: spin starts from the bounces: {moved} of {len(idx)} trajectories go on "
                f"from another start than their current spin (a bounce reading or zero) [{time.perf_counter() - t_ms:.0f} s]")
            for i in frees_spin:
                warm[i] = (shared_ms, local_ms)
        # (A last-resort round adds to the current fit as it stands: its scatter, if any, and the
        # quantities fitted with it are the second stage's start.)
        screened = evaluate(problem, sets, idx, config, warm=warm, cross_validate=False,
                            iterations=config.iterations_screen, fixed_laws=last_resort,
                            second_warm=[current.local] * len(sets) if last_resort else None)
        # A stalled candidate is screened again from the early-flight states, the better fit kept
        # (not an explanation of last resort: its laws stay the current fit's).
        stalled = [] if last_resort else _stalled(current, screened, sets, frees_spin)
        _refit_from_early_states(problem, config, current, screened, sets, stalled, idx)
        probed = [] if last_resort else _refit_from_probes(problem, config, current, screened, sets, idx)
        order = sorted(range(len(sets)), key=lambda i: screened[i].bic)
        log(f"[sysid] round {round_no} screen (in-sample rmse, best BIC first): "
            + ", ".join(f"{names[i]} {screened[i].rmse * 1e3:.1f} mm" for i in order)
            + (f" ({len(stalled)} stalled, screened again from the early-flight states)" if stalled else "")
            + (f" ({', '.join(names[i] for i in probed)} from their probe start)" if probed else ""))
        keep = [i for i in order[:config.screen_keep] if screened[i].rmse < current.rmse * (1 - 0.5 * config.min_relative_gain)]
        for i in order:
            if i not in keep:
                steps.append(_step_record(screened[i], current, round_no, names[i], False, screened_out=True))
        if not keep:
            if go_on_to_last_resort("no candidate lowers the in-sample error"):
                continue
            log(f"[sysid] round {round_no}: no candidate lowers the in-sample error: stop")
            break
        # The kept ones start their selection fits from the better of their screened fit and one
        # from the early-flight states (a wind the screen moved only part of the way); stalled
        # candidates had theirs already, and the spin multistart's have starts of their own.
        if not last_resort:
            _refit_from_early_states(problem, config, current, screened, sets,
                                     [i for i in keep if i not in frees_spin + stalled], idx)
        evals = evaluate(problem, [sets[i] for i in keep], idx, config,
                         warm=[_warm(current) if last_resort else _warm(screened[i]) for i in keep],
                         iterations=config.iterations_select, fixed_laws=last_resort,
                         second_warm=[screened[i].local for i in keep] if last_resort else None)
        at_bound = {i for i, ev in zip(keep, evals) if _at_bound(problem, ev, names[i])}
        scored = []
        for i, ev in zip(keep, evals):
            z, gain, z_fc, gain_fc = _compare(current, ev, floor)
            # The held-out error must fall significantly; the forecast (which per-trajectory
            # freedom cannot game: it sees only the flight before the bounce) must not get worse.
            significant = _passes(z, gain, z_fc, gain_fc, config) and i not in at_bound
            scored.append((i, ev, z, gain, significant, z_fc, gain_fc))
        good = [s for s in scored if s[4]]
        confirmed = {}
        if not good and len(idx) < n_all:
            # Near significance: the held-out error falls by the rule at the lower bar, or the
            # forecast gains by it while the held-out error does not rise (a contact law whose
            # cross-validated subset fits go elsewhere can still forecast the flights after a bounce).
            near = [s for s in scored if s[0] not in at_bound
                    and (_passes(s[2], s[3], s[5], s[6], config, z_bar=config.confirm_z)
                         or (s[5] > config.confirm_z and s[6] > config.min_relative_gain and s[3] > 0))]
            if near:
                # The subset lacks the power to tell (a few trajectories carry a small effect): every
                # such candidate is tested again on all trajectories by the same rule, and of those
                # that pass the simplest of the best is taken, as a choice between significant ones
                # is made. Testing them all, not the subset's favourite alone, keeps the path from
                # hanging on the round-off of a 32-trajectory fit.
                t_c = time.perf_counter()
                on_all(current)
                evs_all = evaluate(problem, [sets[c[0]] for c in near], np.arange(n_all), config,
                                   warm=[_warm(all_current)] * len(near))
                passed = []
                for cand, ev_all in zip(near, evs_all):
                    z_a, gain_a, zf_a, gf_a = _compare(all_current, ev_all, floor)
                    ok = _passes(z_a, gain_a, zf_a, gf_a, config) and not _at_bound(problem, ev_all, names[cand[0]])
                    confirmed[names[cand[0]]] = {
                        "effect": names[cand[0]], "n_trajectories": n_all, "paired_z": float(z_a),
                        "relative_gain": float(gain_a), "forecast_paired_z": float(zf_a),
                        "forecast_relative_gain": float(gf_a), "holdout_rmse_m": float(ev_all.holdout_rmse),
                        "forecast_rmse_m": float(ev_all.forecast_rmse), "significant": bool(ok)}
                    log(f"[sysid] round {round_no}: {names[cand[0]]} near significance on the {len(idx)}-trajectory "
                        f"subset (z {cand[2]:.1f}, forecast z {cand[5]:.1f}); on all {n_all}: held-out "
                        f"{all_current.holdout_rmse:.4f} -> {ev_all.holdout_rmse:.4f} gain {gain_a:+.3f} z {z_a:.1f}, "
                        f"forecast gain {gf_a:+.3f} z {zf_a:.1f}{'  <- significant' if ok else ''}")
                    if ok:
                        passed.append((cand[0], ev_all, z_a, gain_a, ok, zf_a, gf_a))
                log(f"[sysid] round {round_no}: {len(near)} near-significant candidate(s) tested on all {n_all} "
                    f"[{time.perf_counter() - t_c:.0f} s]")
                if passed:
                    pick = _simplest(passed, config)
                    good = [next(c for c in near if c[0] == pick[0])]    # its subset fit goes on
                    all_current = pick[1]     # the new set on every trajectory: finalize's, if it stays
        choice = None
        if good:
            choice = _simplest(good, config)
        for i, ev, z, gain, significant, z_fc, gain_fc in scored:
            extra = {"on_all_trajectories": confirmed[names[i]]} if names[i] in confirmed else {}
            if i in at_bound:
                extra["at_bound"] = True
            steps.append(_step_record(ev, current, round_no, names[i], choice is not None and i == choice[0],
                                      paired_z=z, relative_gain=gain, forecast_paired_z=z_fc,
                                      forecast_relative_gain=gain_fc, significant=significant, **extra))
            log(f"[sysid] round {round_no}: {names[i]:<18} held-out {ev.holdout_rmse:.4f} forecast "
                f"{ev.forecast_rmse:.4f} gain {gain:+.3f} z {z:.1f} forecast gain {gain_fc:+.3f} z {z_fc:.1f} dBIC {ev.bic - current.bic:.0f}"
                f"{'  (at a bound of its range: a stand-in, not taken)' if i in at_bound else ''}"
                f"{'  <- accepted' if choice is not None and i == choice[0] else ''}")
        if choice is None:
            if go_on_to_last_resort("no candidate lowers held-out/forecast error significantly"):
                continue
            log(f"[sysid] round {round_no}: no candidate lowers held-out/forecast error significantly: stop")
            break
        current = choice[1]
        last_resort = False         # with it in, the laws are screened again
    deferred = []
    if current.effects:
        current, deferred = _prune(problem, config, current, idx, len({s["round"] for s in steps}) + 1, steps, log)
    weak = [s["effect"] for s in steps if s.get("accepted") and s["effect"] in current.effects
            and "on_all_trajectories" not in s and s.get("paired_z", np.inf) < RECHECK_Z * config.significance_z]
    # ... and the effects whose backward check the subset could not judge (_prune's deferred).
    weak += [e for e in deferred if e not in weak]
    if weak and len(idx) < n_all:
        # Effects the subset accepted by a small margin are tested again on every trajectory by
        # the acceptance rule itself (a shared wind can win 32 throws' held-out error and lose
        # 90 throws' forecast: a compensation, not an effect).
        on_all(current)
        current, all_current = _recheck_on_all(problem, config, current, all_current, weak,
                                               len({s["round"] for s in steps}) + 1, steps, log)
    out = finalize(problem, config, current, baseline_search, idx, log, baseline=all_base,
                   final=all_current if all_current is not None and all_current.effects == current.effects else None)
    stand_ins = [e for e in out["final"].effects if _at_bound(problem, out["final"], e)]
    accepted_in = {s["effect"]: s["round"] for s in steps if s.get("accepted") and s["effect"] in stand_ins}
    if stand_ins and min(accepted_in.values(), default=0) in history:
        r = min(accepted_in.values())
        start, before = history[r]
        for effect in stand_ins:
            sl = [E.SHARED_INDEX[x] for x in E.EFFECTS[effect].slots if x in E.SHARED_INDEX]
            rec = next(s for s in steps if s.get("accepted") and s["effect"] == effect)
            before.append({**rec, "accepted": False, "at_bound_on_all": True, "removed_in_round": r,
                           "values_on_all": [np.asarray(out["final"].shared[x]).tolist() for x in sl]})
        log(f"[sysid] final: {', '.join(stand_ins)} at a bound of its range on all {n_all} trajectories "
            f"(held-out {out['final'].holdout_rmse:.4f} m): a stand-in; the search goes on from round {r} without it")
        return search(problem, config, log, _resume={
            "current": start, "baseline_search": baseline_search, "steps": before, "round": r,
            "banned": banned + tuple(stand_ins), "all_base": out["baseline"]})
    log(f"[sysid] search + final took {time.perf_counter() - t0:.0f} s")
    return {**out, "steps": steps, "search_idx": idx}


def _refit_from_early_states(problem: Problem, config: LoopConfig, current: Evaluation, fits: list[Evaluation],
                             sets: list[tuple[str, ...]], which: list[int], idx: np.ndarray) -> None:
    """Screen-length fits of sets[i], i in `which`, from the trajectories' early-flight states (the
    starting model's fit of each one's flight before its first bounce) under the current shared
    values; each replaces fits[i] where it fits better in-sample. The current optimum's states have
    bent to absorb what a candidate explains, and from them its fit can stall: a 0.5 m/s wind, 30 Hz
    throws, took no step in four iterations on one 32-throw subset and stopped at 0.41 m/s and 3.5 mm
    (floor 3.4 mm) on all 40, while from the early states it reached 0.50 m/s and 3.2 mm in four."""
    if not which or problem.early_local is None:
        return
    state = E.free_masks(())[1]
    early = problem.early_local[idx]
    local = np.where(state & np.isfinite(early), early, current.local).astype(np.float32)
    _screen_again(problem, config, fits, sets, which,
                  [_reset_warm(problem, sets[i], current.shared, local, idx) for i in which], idx)


def _screen_again(problem: Problem, config: LoopConfig, fits: list[Evaluation], sets: list[tuple[str, ...]],
                  which: list[int], warm: list, idx: np.ndarray, iterations: int | None = None) -> list[int]:
    """Screen-length fits (or `iterations` long) of sets[i], i in `which`, from the starts `warm`;
    each replaces fits[i] where it fits better in-sample. Returns the indices replaced."""
    if not which:
        return []
    tried = evaluate(problem, [sets[i] for i in which], idx, config, warm=warm, cross_validate=False,
                     iterations=iterations or config.iterations_screen)
    better = [i for i, ev in zip(which, tried) if ev.insample_sse.sum() < fits[i].insample_sse.sum()]
    for i, ev in zip(which, tried):
        if i in better:
            fits[i] = ev
    return better


def _new_shared(current: Evaluation, sets: list[tuple[str, ...]]) -> list[np.ndarray]:
    """Per set, the shared parameters it frees that the current set does not."""
    now = E.free_masks(current.effects)[0]
    return [E.free_masks(st)[0] & ~now for st in sets]


def _refit_from_probes(problem: Problem, config: LoopConfig, current: Evaluation, fits: list[Evaluation],
                       sets: list[tuple[str, ...]], idx: np.ndarray) -> list[int]:
    """Screen-length fits of the candidates whose new shared slots have a probe value
    (effects.Slot.probe), started there instead of at the neutral value; each replaces fits[i]
    where it fits better in-sample. Returns the indices replaced. Once the spins and states have
    adapted to a model without it, the neutral value of a contact law can be a local minimum: a
    2 mm normal-force offset under friction, free spins and a wind stayed at 0.17 mm from 0 and
    went to 1.57 mm from 2 mm (NOTES.md, the normal force ahead of the centre)."""
    which, warm = [], []
    for i, new in enumerate(_new_shared(current, sets)):
        probes = [s for s in E.SHARED_SLOTS if s.probe is not None and new[E.SHARED_INDEX[s.name]].all()]
        if not probes:
            continue
        shared = current.shared.copy()
        for s in probes:
            shared[E.SHARED_INDEX[s.name]] = s.probe
        which.append(i)
        warm.append((shared.astype(np.float32), current.local))
    # A selection-length fit: from a probe start far from the current optimum, four LM steps can
    # stop short of the basin they are in (the composite's offset in round 5: 4.9 mm at four steps
    # in one run, 3.5 mm in another whose earlier rounds differed only by round-off).
    return _screen_again(problem, config, fits, sets, which, warm, idx, iterations=config.iterations_select)


def _stalled(current: Evaluation, screened: list[Evaluation], sets: list[tuple[str, ...]], skip: list[int]) -> list[int]:
    """Candidates whose new shared parameters the screen left where they started (no step taken).
    (`skip`: candidates with a start of their own, the spin multistart.)"""
    new_free = _new_shared(current, sets)
    return [i for i in range(len(sets)) if i not in skip and new_free[i].any()
            and np.array_equal(screened[i].shared[new_free[i]], current.shared[new_free[i]])]


def _on_all(problem: Problem, config: LoopConfig, current: Evaluation, start_local: np.ndarray, idx: np.ndarray,
            log=print) -> Evaluation:
    """`current`'s effect set on every trajectory: each one's own quantities under the search's
    shared values (from `start_local`, with restarts where they fit badly), then everything,
    cross-validated."""
    n_all = problem.traj.n_trajectories
    local = _own_quantities(problem, config, current, start_local, idx, log)
    log(f"[sysid] own quantities of all {n_all} under the search's shared values: done")
    return evaluate(problem, [current.effects], np.arange(n_all), config, warm=[(current.shared, local)])[0]


def finalize(problem: Problem, config: LoopConfig, current: Evaluation, baseline_search: Evaluation,
             idx: np.ndarray, log=print, baseline: Evaluation | None = None,
             final: Evaluation | None = None) -> dict:
    """Final numbers of the baseline and the selected effect set on every trajectory (the search
    may have used a subset); `baseline`, `final`: those already evaluated on all of them."""
    n_all = problem.traj.n_trajectories
    floor = problem.seg.noise_floor_m
    selected = current.effects
    all_idx = np.arange(n_all)
    if len(idx) == n_all:
        baseline, final = baseline_search, current
    else:
        log(f"[sysid] final evaluation of baseline and {list(selected) or 'baseline'} on all {n_all} trajectories")
        if baseline is None:
            baseline = evaluate(problem, [()], all_idx, config)[0]
        log(f"[sysid] baseline on all {n_all}: held-out {baseline.holdout_rmse:.4f} m, forecast {baseline.forecast_rmse:.4f} m")
        if not selected:
            final = baseline
        elif final is None:
            final = _on_all(problem, config, current, baseline.local, idx, log)
    return {"baseline": baseline, "final": final}
