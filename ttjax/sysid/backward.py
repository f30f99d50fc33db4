"""The backward checks, once the forward rounds stop: every accepted effect must still earn its place
given the others. On the search subset each set one step simpler is held against the current one
(_prune); effects the subset accepted by a small margin, or could not judge, are tested again on
every trajectory (_recheck_on_all); and a sensing effect that the final fit on every trajectory takes
to a bound of its range (a stand-in) sends the search back to the round that accepted it, without it
(stand_in_restart)."""

from __future__ import annotations

import time

import numpy as np

from ttjax.sysid import effects as E
from ttjax.sysid.accept import _at_bound, _compare, _passes
from ttjax.sysid.evaluation import Evaluation, _warm, evaluate
from ttjax.sysid.problem import LoopConfig, Problem
from ttjax.sysid.records import _check_record, _mark_removed, stand_in_records
from ttjax.sysid.search_state import SearchState, on_all
from ttjax.sysid.starts import _reset_warm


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


def _weak(config: LoopConfig, steps: list[dict], effects: tuple[str, ...], deferred: list[str]) -> list[str]:
    """The effects of `effects` that the subset accepted by a small margin (below RECHECK_Z x
    significance_z, and not on every trajectory's evidence), and those whose backward check the
    subset could not judge (_prune's deferred)."""
    weak = [s["effect"] for s in steps if s.get("accepted") and s["effect"] in effects
            and "on_all_trajectories" not in s and s.get("paired_z", np.inf) < RECHECK_Z * config.significance_z]
    return weak + [e for e in deferred if e not in weak]


def backward_checks(problem: Problem, config: LoopConfig, state: SearchState, log=print) -> SearchState:
    """_prune on the search subset, then _recheck_on_all of the weak effects (where the subset is not
    every trajectory); each check's records are added as one more round."""
    steps = list(state.steps)
    current, deferred = state.current, []
    if current.effects:
        current, deferred = _prune(problem, config, current, state.idx, state.rounds_recorded() + 1, steps, log)
    state = state.replace(current=current, steps=tuple(steps))
    weak = _weak(config, steps, current.effects, deferred)
    if weak and len(state.idx) < problem.traj.n_trajectories:
        # Effects the subset accepted by a small margin are tested again on every trajectory by
        # the acceptance rule itself (a shared wind can win 32 throws' held-out error and lose
        # 90 throws' forecast: a compensation, not an effect).
        state = on_all(problem, config, state, log)
        steps = list(state.steps)
        current, all_current = _recheck_on_all(problem, config, state.current, state.all_current, weak,
                                               state.rounds_recorded() + 1, steps, log)
        state = state.replace(current=current, all_current=all_current, steps=tuple(steps))
    return state


def stand_in_restart(problem: Problem, state: SearchState, out: dict, log=print) -> SearchState | None:
    """Where the final fit on every trajectory (`out`, finalize's) takes a sensing effect to a bound of
    its range (_at_bound: a stand-in), the state to search on from the round that accepted it, without
    it (banned; the records before that round, and one per stand-in); else None."""
    final = out["final"]
    stand_ins = [e for e in final.effects if _at_bound(problem, final, e)]
    accepted_in = {s["effect"]: s["round"] for s in state.steps if s.get("accepted") and s["effect"] in stand_ins}
    history = {r: (start, before) for r, start, before in state.history}
    if not stand_ins or min(accepted_in.values(), default=0) not in history:
        return None
    r = min(accepted_in.values())
    start, before = history[r]
    log(f"[sysid] final: {', '.join(stand_ins)} at a bound of its range on all {problem.traj.n_trajectories} trajectories "
        f"(held-out {final.holdout_rmse:.4f} m): a stand-in; the search goes on from round {r} without it")
    return SearchState(idx=state.idx, current=start, baseline_search=state.baseline_search,
                       steps=before + tuple(stand_in_records(state.steps, final, stand_ins, r)), round_no=r - 1,
                       banned=state.banned + tuple(stand_ins), all_base=out["baseline"])
