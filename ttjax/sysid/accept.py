"""The acceptance rule: a candidate joins where its held-out error falls significantly against the
current set's (a paired test over trajectories) and its forecast does not get worse, or the other way
round; a sensing effect at a bound of its range is a stand-in, never taken; of those that pass, the
simplest of the best. Where nothing passes on the search subset, the candidates near significance
are tested again by the same rule on every trajectory."""

from __future__ import annotations

import math
import time

import numpy as np

from ttjax.sysid import effects as E
from ttjax.sysid.evaluation import Evaluation, _warm, evaluate
from ttjax.sysid.problem import LoopConfig, Problem
from ttjax.sysid.search_state import SearchState, on_all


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


def score(problem: Problem, config: LoopConfig, current: Evaluation, names: list[str], keep: list[int],
          evals: list[Evaluation]) -> tuple[list, set]:
    """(scored, at_bound): per kept candidate i (fitted as evals), the tuple (i, Evaluation, z, gain,
    significant, z_fc, gain_fc) against `current`; and the candidates at a bound of their range."""
    floor = problem.seg.noise_floor_m
    at_bound = {i for i, ev in zip(keep, evals) if _at_bound(problem, ev, names[i])}
    scored = []
    for i, ev in zip(keep, evals):
        z, gain, z_fc, gain_fc = _compare(current, ev, floor)
        # The held-out error must fall significantly; the forecast (which per-trajectory
        # freedom cannot game: it sees only the flight before the bounce) must not get worse.
        significant = _passes(z, gain, z_fc, gain_fc, config) and i not in at_bound
        scored.append((i, ev, z, gain, significant, z_fc, gain_fc))
    return scored, at_bound


def near_significant(config: LoopConfig, scored: list, at_bound: set) -> list:
    """Near significance: the held-out error falls by the rule at the lower bar, or the
    forecast gains by it while the held-out error does not rise (a contact law whose
    cross-validated subset fits go elsewhere can still forecast the flights after a bounce)."""
    return [s for s in scored if s[0] not in at_bound
            and (_passes(s[2], s[3], s[5], s[6], config, z_bar=config.confirm_z)
                 or (s[5] > config.confirm_z and s[6] > config.min_relative_gain and s[3] > 0))]


def confirm_on_all(problem: Problem, config: LoopConfig, state: SearchState, near: list, sets: list,
                   names: list[str], log=print) -> tuple[SearchState, list, dict]:
    """The subset lacks the power to tell (a few trajectories carry a small effect): every
    candidate near significance is tested again on all trajectories by the same rule. Testing them
    all, not the subset's favourite alone, keeps the path from hanging on the round-off of a
    32-trajectory fit. Returns (state with all_base and all_current fitted, the candidates that pass
    there (scored tuples of their fits on all), their records by name)."""
    floor = problem.seg.noise_floor_m
    n_all = problem.traj.n_trajectories
    t_c = time.perf_counter()
    state = on_all(problem, config, state, log)
    all_current = state.all_current
    evs_all = evaluate(problem, [sets[c[0]] for c in near], np.arange(n_all), config,
                       warm=[_warm(all_current)] * len(near))
    passed, confirmed = [], {}
    for cand, ev_all in zip(near, evs_all):
        z_a, gain_a, zf_a, gf_a = _compare(all_current, ev_all, floor)
        ok = _passes(z_a, gain_a, zf_a, gf_a, config) and not _at_bound(problem, ev_all, names[cand[0]])
        confirmed[names[cand[0]]] = {
            "effect": names[cand[0]], "n_trajectories": n_all, "paired_z": float(z_a),
            "relative_gain": float(gain_a), "forecast_paired_z": float(zf_a),
            "forecast_relative_gain": float(gf_a), "holdout_rmse_m": float(ev_all.holdout_rmse),
            "forecast_rmse_m": float(ev_all.forecast_rmse), "significant": bool(ok)}
        log(f"[sysid] round {state.round_no}: {names[cand[0]]} near significance on the {len(state.idx)}-trajectory "
            f"subset (z {cand[2]:.1f}, forecast z {cand[5]:.1f}); on all {n_all}: held-out "
            f"{all_current.holdout_rmse:.4f} -> {ev_all.holdout_rmse:.4f} gain {gain_a:+.3f} z {z_a:.1f}, "
            f"forecast gain {gf_a:+.3f} z {zf_a:.1f}{'  <- significant' if ok else ''}")
        if ok:
            passed.append((cand[0], ev_all, z_a, gain_a, ok, zf_a, gf_a))
    log(f"[sysid] round {state.round_no}: {len(near)} near-significant candidate(s) tested on all {n_all} "
        f"[{time.perf_counter() - t_c:.0f} s]")
    return state, passed, confirmed


def choose(problem: Problem, config: LoopConfig, state: SearchState, names: list[str], sets: list,
           scored: list, at_bound: set, log=print) -> tuple[SearchState, tuple | None, dict]:
    """The round's choice (a scored tuple, None where nothing passes): the simplest of the significant
    candidates, or where there are none on the search subset, of those near significance that pass on
    every trajectory (its subset fit goes on; its fit on all becomes the state's all_current).
    Returns (state, choice, the near-significance tests' records by name)."""
    good = [s for s in scored if s[4]]
    confirmed = {}
    if not good and len(state.idx) < problem.traj.n_trajectories:
        near = near_significant(config, scored, at_bound)
        if near:
            # Of those that pass on all, the simplest of the best is taken, as a choice between
            # significant ones is made.
            state, passed, confirmed = confirm_on_all(problem, config, state, near, sets, names, log)
            if passed:
                pick = _simplest(passed, config)
                good = [next(c for c in near if c[0] == pick[0])]    # its subset fit goes on
                state = state.replace(all_current=pick[1])   # the new set on every trajectory: finalize's, if it stays
    return state, (_simplest(good, config) if good else None), confirmed
