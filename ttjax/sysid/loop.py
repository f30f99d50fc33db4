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
import jax.numpy as jnp
import numpy as np

from ttjax import ball
from ttjax.sysid import effects as E
from ttjax.sysid.fit import Fitter
from ttjax.sysid.io import Trajectories
from ttjax.sysid.segment import Segmentation


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """Knobs of the search (CLI options); the defaults are what the reports were made with."""

    folds: int = 4
    search_trajectories: int = 64       # the selection runs on this many; final numbers on all
    screen_keep: int = 3                # candidates per round that get CV + forecast
    significance_z: float = 3.0         # paired test across trajectories
    min_relative_gain: float = 0.03     # and at least this much lower combined RMSE
    equal_margin: float = 0.05          # "explain about equally": prefer the lower BIC
    floor_stop: float = 1.05            # stop when held-out RMSE <= this x noise floor
    unexplained_ratio: float = 1.3      # held-out above this x floor at the end: say so
    max_rounds: int = 6
    fit_dt_s: float = 0.016             # RK4 step of the fit (the bounce is found inside it)
    iterations_full: int = 40
    iterations_screen: int = 8          # warm-started from the current optimum
    iterations_cv: int = 5              # warm-started from the full fit
    iterations_forecast: int = 20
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


_FITTERS: dict = {}


def _fitter(spec: E.ModelSpec, fixed: ball.BallParams, n_trajectories: int) -> Fitter:
    """One compiled fitter per model structure and fixed constants (shared by every run in a process)."""
    # Small sets (tests, a few throws) run in small chunks: padding a 9-row fit to 64 rows wastes 7x.
    chunk = 16 if n_trajectories <= 24 else 64
    key = (spec, chunk, tuple(np.asarray(x).tobytes() for x in jax.tree.leaves(fixed)))
    if key not in _FITTERS:
        _FITTERS[key] = Fitter(E.make_residual(spec, fixed), E.N_SHARED, E.N_LOCAL, chunk_rows=chunk)
    return _FITTERS[key]


def initial_states(traj: Trajectories, seg: Segmentation) -> np.ndarray:
    """(N, p) starting per-trajectory quantities from a quadratic fit of the first flight."""
    first = seg.inlier & (seg.segment == 0)
    few = first.sum(1) < 6
    first = np.where(few[:, None], seg.inlier & (np.cumsum(seg.inlier, 1) <= 8), first)
    w = first.astype(float)
    design = traj.t_s[..., None] ** np.arange(3)
    normal = np.einsum("nld,nl,nle->nde", design, w, design) + 1e-9 * np.eye(3)
    coef = np.linalg.solve(normal, np.einsum("nld,nl,nlk->ndk", design, w, traj.pos_m))
    local = np.zeros((traj.n_trajectories, E.N_LOCAL), np.float32)
    local[:, E.LOCAL_INDEX["pos0_m"]] = coef[:, 0]
    local[:, E.LOCAL_INDEX["vel0_mps"]] = coef[:, 1]
    return local


def prepare(traj: Trajectories, seg: Segmentation, config: LoopConfig) -> Problem:
    base_model, base_params = ball.isr_model()
    _, gao_params = ball.gao_model()
    spec = E.superset_model(base_model, config.fit_dt_s, float(traj.t_s.max()) + config.fit_dt_s)
    # Magnus strength is fixed at the Gao preset: with a free spin only k_M w is identifiable.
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
    data = {"t_s": jnp.asarray(traj.t_s, jnp.float32), "pos_m": jnp.asarray(traj.pos_m, jnp.float32)}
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

    def trajectory_loss(self) -> np.ndarray:
        """Per-trajectory mean squared error, held-out plus forecast (the paired-test unit)."""
        loss = self.holdout_sse / np.maximum(self.count, 1)
        fc = np.where(self.forecast_count > 0, self.forecast_sse / np.maximum(self.forecast_count, 1), 0.0)
        return loss + fc


def _sse(problem: Problem, rows_traj, shared_rows, local_rows, mask_rows):
    data = {k: v[rows_traj] for k, v in problem.data.items()}
    r = problem.fitter.residuals(shared_rows, local_rows, data)
    d2 = np.sum(r.astype(np.float64) ** 2, -1)
    d2 = np.where(mask_rows > 0, d2, 0.0)
    return np.nan_to_num(d2, nan=1e6).sum(1), (mask_rows > 0).sum(1)


def evaluate(problem: Problem, effect_sets: list[tuple[str, ...]], idx: np.ndarray, config: LoopConfig,
             warm: list[tuple[np.ndarray, np.ndarray]] | None = None, cross_validate: bool = True,
             iterations: int | None = None) -> list[Evaluation]:
    """Fit each effect set on trajectories `idx` (all at once), then optionally its k-fold
    held-out and forecast errors. `warm`: per set (shared (q,), local (n, p)) to start from."""
    c_sets, n = len(effect_sets), len(idx)
    masks = [E.free_masks(s) for s in effect_sets]
    fs = np.stack([m[0] for m in masks])
    fl = np.stack([m[1] for m in masks])
    if warm is None:
        # Cold start in two stages: each trajectory's own state from its flight before the first
        # bounce (an easy, bounce-free problem), then everything; a guess that puts the simulated
        # bounce in the wrong place otherwise costs many damped iterations.
        early = problem.fitter.fit(problem.shared0, problem.local_init[idx], {k: v[idx] for k, v in problem.data.items()},
                                   np.zeros(E.N_SHARED, bool), E.free_masks(())[1], np.zeros(len(idx)),
                                   problem.early[idx], problem.seg.noise_floor_m, max_iterations=config.iterations_forecast,
                                   local_lo=problem.local_lo, local_hi=problem.local_hi)
        warm = [(problem.shared0, early.local) for _ in effect_sets]
    rows_traj = np.tile(idx, c_sets)
    group = np.repeat(np.arange(c_sets), n)
    data = {k: v[rows_traj] for k, v in problem.data.items()}
    inl = problem.inlier[rows_traj]
    f = problem.fitter
    kw = dict(lo=problem.lo, hi=problem.hi, local_lo=problem.local_lo, local_hi=problem.local_hi)
    full = f.fit(np.stack([w[0] for w in warm]), np.concatenate([w[1] for w in warm]), data, fs, fl,
                 np.ones(len(rows_traj)), inl, problem.seg.noise_floor_m, group=group,
                 max_iterations=iterations or config.iterations_full, **kw)
    sse, cnt = _sse(problem, rows_traj, full.shared[group], full.local, inl)
    out = []
    for c, s in enumerate(effect_sets):
        sl = slice(c * n, (c + 1) * n)
        out.append(Evaluation(s, full.shared[c], full.shared_cov[c], full.local[sl], full.local_sd[sl],
                              sse[sl], cnt[sl], n_params=E.n_parameters(s, n),
                              nonfinite=int((~np.isfinite(full.cost[sl])).sum())))
    if not cross_validate:
        return out

    k_folds = config.folds
    fold = problem.folds[idx]
    # Cross-validation: problem (set c, fold k) estimates theta on the other folds and fits
    # the held-out trajectories' own quantities given it.
    rows_cv = np.tile(rows_traj, k_folds)
    set_cv = np.tile(group, k_folds)
    fold_cv = np.repeat(np.arange(k_folds), len(rows_traj))
    group_cv = set_cv * k_folds + fold_cv
    traj_fold = np.tile(np.tile(fold, c_sets), k_folds)
    informs = (traj_fold != fold_cv).astype(np.float32)
    data_cv = {k: v[rows_cv] for k, v in problem.data.items()}
    inl_cv = problem.inlier[rows_cv]
    shared_cv0 = np.repeat(full.shared, k_folds, axis=0)
    cv = f.fit(shared_cv0, np.tile(full.local, (k_folds, 1)), data_cv, np.repeat(fs, k_folds, 0),
               np.repeat(fl, k_folds, 0), informs, inl_cv, problem.seg.noise_floor_m, group=group_cv,
               max_iterations=config.iterations_cv, **kw)
    held = informs == 0
    sse_cv, _ = _sse(problem, rows_cv[held], cv.shared[group_cv[held]], cv.local[held], inl_cv[held])

    # Forecast: each trajectory with the theta of the fold that held it out, its own
    # quantities fitted from scratch on the points before its first bounce only.
    group_fc = group * k_folds + np.tile(fold, c_sets)
    theta_fc = cv.shared[group_fc]
    fc = f.fit(cv.shared, problem.local_init[rows_traj], data, np.zeros((len(cv.shared), E.N_SHARED), bool),
               np.repeat(fl, k_folds, 0), np.zeros(len(rows_traj)),
               problem.early[rows_traj], problem.seg.noise_floor_m, group=group_fc,
               max_iterations=config.iterations_forecast,
               local_prior=_spin_axis_prior(problem, full.local, rows_traj, group, fold), **kw)
    late = (problem.late[rows_traj] & problem.forecast_ok[rows_traj][:, None]).astype(np.float32)
    sse_fc, cnt_fc = _sse(problem, rows_traj, theta_fc, fc.local, late)
    # Held-out rows come out of the CV batch in (fold, set, trajectory) order: put them back.
    order = np.lexsort((np.tile(np.arange(n), c_sets * k_folds)[held], set_cv[held]))
    sse_cv = sse_cv[order]
    for c, ev in enumerate(out):
        sl = slice(c * n, (c + 1) * n)
        ev.holdout_sse = sse_cv[sl]
        ev.forecast_sse, ev.forecast_count = sse_fc[sl], cnt_fc[sl]
    return out


def _spin_axis_prior(problem: Problem, fitted_local: np.ndarray, rows_traj: np.ndarray, group: np.ndarray,
                     fold: np.ndarray):
    """Prior for the forecast fits: spin about the flight direction bends no flight (w x v = 0)
    yet sets the sideways kick of a bounce with friction, so a fit on the points before the
    bounce cannot see it; it gets the spread of that component over the trajectories of the
    other folds (their fits saw the bounce). Observable components stay free."""
    spin = E.LOCAL_INDEX["spin0_radps"]
    vel = E.LOCAL_INDEX["vel0_mps"]
    unit = lambda v: v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-6)
    axis_own = unit(problem.local_init[rows_traj][:, vel])                   # (R, 3) before any fit
    along_fit = np.sum(fitted_local[:, spin] * unit(fitted_local[:, vel]), -1)  # (R,)
    rows = len(rows_traj)
    mean = np.zeros((rows, E.N_LOCAL))
    prec = np.zeros((rows, E.N_LOCAL, E.N_LOCAL))
    per_axis_noise2 = problem.seg.noise_floor_m ** 2 / 3.0
    for g in np.unique(group):
        for k in np.unique(fold):
            train = (group == g) & (np.tile(fold, len(np.unique(group))) != k)
            held = (group == g) & (np.tile(fold, len(np.unique(group))) == k)
            if not train.any() or not held.any():
                continue
            m = float(along_fit[train].mean())
            var = float(along_fit[train].var()) + 1.0           # (1 rad/s)^2: never a hard pin
            mean[held, spin] = m * axis_own[held]
            # In the fit's cost units (m^2): the per-axis noise variance over the prior variance.
            prec[np.ix_(np.flatnonzero(held), np.arange(spin.start, spin.stop), np.arange(spin.start, spin.stop))] = \
                (per_axis_noise2 / var) * np.einsum("ni,nj->nij", axis_own[held], axis_own[held])
    return mean, prec


def _candidates(current: tuple[str, ...]) -> list[str]:
    return [e.name for e in E.LIBRARY if e.name not in current and all(r in current for r in e.requires)]


def _step_record(ev: Evaluation, base: Evaluation, round_no: int, effect: str, accepted: bool, **extra) -> dict:
    rec = {"effect": effect, "holdout_rmse_m": ev.holdout_rmse, "forecast_rmse_m": ev.forecast_rmse,
           "accepted": accepted, "round": round_no, "kind": E.EFFECTS[effect].kind, "rmse_m": ev.rmse,
           "n_params": ev.n_params, "delta_bic": ev.bic - base.bic}
    rec.update(extra)
    return rec


def search(problem: Problem, config: LoopConfig, log=print) -> dict:
    """Greedy forward selection; returns baseline/final evaluations on all trajectories and the steps."""
    n_all = problem.traj.n_trajectories
    rng = np.random.default_rng(config.seed + 1)
    idx = np.sort(rng.choice(n_all, min(n_all, config.search_trajectories), replace=False))
    floor = problem.seg.noise_floor_m
    t0 = time.perf_counter()
    current = evaluate(problem, [()], idx, config)[0]
    baseline_search = current
    log(f"[sysid] baseline on {len(idx)} trajectories: rmse {current.rmse:.4f} m, held-out "
        f"{current.holdout_rmse:.4f} m, forecast {current.forecast_rmse:.4f} m (noise floor {floor:.4f} m) "
        f"[{time.perf_counter() - t0:.0f} s]")
    steps: list[dict] = []
    for round_no in range(1, config.max_rounds + 1):
        if current.holdout_rmse <= config.floor_stop * floor:
            log(f"[sysid] at the noise floor: stop")
            break
        names = _candidates(current.effects)
        if not names:
            break
        sets = [current.effects + (name,) for name in names]
        warm = [(current.shared, current.local)] * len(sets)
        screened = evaluate(problem, sets, idx, config, warm=warm, cross_validate=False,
                            iterations=config.iterations_screen)
        order = sorted(range(len(sets)), key=lambda i: screened[i].bic)
        keep = [i for i in order[:config.screen_keep] if screened[i].rmse < current.rmse * (1 - 0.5 * config.min_relative_gain)]
        for i in order:
            if i not in keep:
                steps.append(_step_record(screened[i], current, round_no, names[i], False, screened_out=True))
        if not keep:
            log(f"[sysid] round {round_no}: no candidate lowers the in-sample error: stop")
            break
        evals = evaluate(problem, [sets[i] for i in keep], idx, config,
                         warm=[(screened[i].shared, screened[i].local) for i in keep],
                         iterations=config.iterations_screen)
        base_loss = current.trajectory_loss()
        base_score = math.sqrt(base_loss.sum())
        scored = []
        for i, ev in zip(keep, evals):
            diff = base_loss - ev.trajectory_loss()
            z = float(diff.mean() / (diff.std(ddof=1) / math.sqrt(len(diff)) + 1e-30))
            gain = 1.0 - math.sqrt(ev.trajectory_loss().sum()) / base_score
            not_worse = (ev.holdout_rmse <= 1.05 * current.holdout_rmse and
                         ev.forecast_rmse <= 1.05 * current.forecast_rmse)
            significant = z > config.significance_z and gain > config.min_relative_gain and not_worse
            scored.append((i, ev, z, gain, significant))
        good = [s for s in scored if s[4]]
        choice = None
        if good:
            best_gain = max(s[3] for s in good)
            # Explaining about equally well: take the simpler explanation (lowest BIC), which
            # favours a few shared parameters over per-trajectory freedom.
            near = [s for s in good if s[3] >= best_gain - config.equal_margin * max(best_gain, 1e-9) - config.equal_margin * 0.2]
            choice = min(near, key=lambda s: s[1].bic)
        for i, ev, z, gain, significant in scored:
            steps.append(_step_record(ev, current, round_no, names[i], choice is not None and i == choice[0],
                                      paired_z=z, relative_gain=gain, significant=significant))
            log(f"[sysid] round {round_no}: {names[i]:<18} held-out {ev.holdout_rmse:.4f} forecast "
                f"{ev.forecast_rmse:.4f} gain {gain:+.3f} z {z:.1f} dBIC {ev.bic - current.bic:.0f}"
                f"{'  <- accepted' if choice is not None and i == choice[0] else ''}")
        if choice is None:
            log(f"[sysid] round {round_no}: no candidate lowers held-out/forecast error significantly: stop")
            break
        current = choice[1]
    selected = current.effects

    # Final numbers on every trajectory (the search may have used a subset).
    all_idx = np.arange(n_all)
    if len(idx) == n_all:
        baseline, final = baseline_search, current
    else:
        log(f"[sysid] final evaluation of baseline and {list(selected) or 'baseline'} on all {n_all} trajectories")
        baseline = evaluate(problem, [()], all_idx, config)[0]
        final = baseline
        if selected:
            # Warm start where the search ended (its shared values, each trajectory's baseline state,
            # latents at neutral): a cold joint start with free spins stalls far from the optimum.
            # Each trajectory's own quantities first, given those shared values (independent small
            # problems that converge fast), then everything jointly.
            own = problem.fitter.fit(current.shared, baseline.local, problem.data, np.zeros(E.N_SHARED, bool),
                                     E.free_masks(selected)[1], np.zeros(n_all), problem.inlier, floor,
                                     max_iterations=config.iterations_forecast,
                                     local_lo=problem.local_lo, local_hi=problem.local_hi)
            final = evaluate(problem, [selected], all_idx, config, warm=[(current.shared, own.local)])[0]
    log(f"[sysid] search + final took {time.perf_counter() - t0:.0f} s")
    return {"baseline": baseline, "final": final, "steps": steps, "search_idx": idx}
