"""Where fits start: each trajectory's own quantities under given shared values (with spin restarts
where a fit stopped in another basin), warm starts moved between effect sets, and a set's fit on every
trajectory from the search subset's (`_on_all`)."""

from __future__ import annotations

import numpy as np

from ttjax.ball.params import shell_inertia_factor
from ttjax.sysid import effects as E
from ttjax.sysid.evaluation import Evaluation, _flight_frames, _spin_prior, _sse, _warm, evaluate
from ttjax.sysid.problem import LoopConfig, Problem
from ttjax.sysid.segment import bounce_spin, bounce_velocities

# Spin starts from a bounce: the rolling estimate of the slip before it, and a sliding bounce's
# larger slip in the same direction (segment.bounce_spin).
BOUNCE_SLIP_SCALES = (1.0, 2.0, 4.0)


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
    with 2x and 4x the rolling slip; segment.bounce_spin), NaN where it has none: the spin slot's
    parameters of those spins (effects.unbounded_spin; a reading above the bound starts just under it)."""
    if problem.bounce_spin is None:
        problem.bounce_spin = E.unbounded_spin(bounce_spin(problem.traj, problem.seg, float(problem.base_params.radius_m),
                                                           shell_inertia_factor(), BOUNCE_SLIP_SCALES,
                                                           _bounce_velocities(problem)))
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


def _reset_warm(problem: Problem, effects: tuple[str, ...], shared: np.ndarray, local: np.ndarray,
                idx: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A warm start for `effects` from another set's fit: the parameters this set does not free go
    back to the starting model's values (a dropped wind blows no more, a dropped spin spins no more)."""
    fs, fl = E.free_masks(effects)
    return (np.where(fs, shared, problem.shared0).astype(np.float32),
            np.where(fl, local, problem.local_init[idx]).astype(np.float32))


def _on_all(problem: Problem, config: LoopConfig, current: Evaluation, start_local: np.ndarray, idx: np.ndarray,
            log=print) -> Evaluation:
    """`current`'s effect set on every trajectory: each one's own quantities under the search's
    shared values (from `start_local`, with restarts where they fit badly), then everything,
    cross-validated."""
    n_all = problem.traj.n_trajectories
    local = _own_quantities(problem, config, current, start_local, idx, log)
    log(f"[sysid] own quantities of all {n_all} under the search's shared values: done")
    return evaluate(problem, [current.effects], np.arange(n_all), config, warm=[(current.shared, local)])[0]
