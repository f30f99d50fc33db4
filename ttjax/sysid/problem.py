"""The search's problem: its knobs (LoopConfig), and the data, masks, bounds and compiled fitter of a
set of trajectories under the superset model (Problem, prepare)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ttjax import ball
from ttjax.sysid import effects as E
from ttjax.sysid.fit import Fitter
from ttjax.sysid.io import Trajectories
from ttjax.sysid.segment import Segmentation, at_net, masked_quadratic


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
    toss: np.ndarray | None = None   # (N,) bool: tosses (segment.tosses), whose spin the model holds at 0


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


def prepare(traj: Trajectories, seg: Segmentation, config: LoopConfig, tosses: np.ndarray | None = None) -> Problem:
    """The problem of `traj` under the superset model. `tosses` (N,) bool: trajectories whose spin the model
    holds at 0 (segment.tosses; the data carry the flag as `spin_read` only where some trajectory is one, so
    a set without tosses runs the same programs as before)."""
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
    toss = None if tosses is None or not np.any(tosses) else np.asarray(tosses, bool)
    if toss is not None:
        data["spin_read"] = np.repeat((~toss).astype(np.float32)[:, None], traj.t_s.shape[1], axis=1)
    return Problem(traj, seg, spec, fitter, fixed, base_model, base_params, shared0, initial_states(traj, seg),
                   data, inlier, early.astype(np.float32), late, forecast_ok, folds, lo, hi, llo, lhi, toss=toss)
