"""The effect search as explicit rounds over a SearchState: from the starting model, each forward
round screens the candidates, fits the best few cross-validated and takes the simplest that passes the
acceptance rule; where the laws stop, a last-resort round may follow; then the backward checks, the
final numbers on every trajectory, and (where a stand-in is found there) the search again from the
round that took it."""

from __future__ import annotations

import time

import numpy as np

from ttjax.sysid import accept, backward, candidates, last_resort, records
from ttjax.sysid.evaluation import Evaluation, evaluate
from ttjax.sysid.problem import LoopConfig, Problem
from ttjax.sysid.search_state import SearchState, start
from ttjax.sysid.starts import _on_all


def forward_round(problem: Problem, config: LoopConfig, state: SearchState, log=print) -> tuple[SearchState, bool]:
    """One forward round from `state`: (the state after it, whether another round follows)."""
    at_floor = state.current.holdout_rmse <= config.floor_stop * problem.seg.noise_floor_m
    if last_resort.past_max_rounds(state, config.max_rounds):
        # Past max_rounds (and the rounds last-resort work added): the explanations of last resort left
        # still get their round, and the laws one more after each one taken.
        opened = None if at_floor else last_resort.open_round(
            state, f"the search's {config.max_rounds} rounds are used", log)
        if opened is None:
            return state, False
        state = opened
    round_no = state.round_no + 1
    state = state.replace(round_no=round_no, history=state.history + ((round_no, state.current, state.steps),))
    if at_floor:
        log("[sysid] at the noise floor: stop")
        return state, False
    names = candidates.round_names(state)
    if not names:
        return last_resort.stop_or_open(state, "no candidate left", log, say_stop=False)
    sc = candidates.screen(problem, config, state, names, log)
    state = state.add(*candidates.screened_out(state, sc))
    if not sc.keep:
        return last_resort.stop_or_open(state, "no candidate lowers the in-sample error", log)
    evals = candidates.select_fits(problem, config, state, sc)
    scored, at_bound = accept.score(problem, config, state.current, names, sc.keep, evals)
    state, choice, confirmed = accept.choose(problem, config, state, names, sc.sets, scored, at_bound, log)
    state = state.add(*records.round_records(state.current, round_no, names, scored, choice, at_bound, confirmed, log))
    if choice is None:
        return last_resort.stop_or_open(state, "no candidate lowers held-out/forecast error significantly", log)
    return state.replace(current=choice[1], last_resort=False), True      # with it in, the laws are screened again


def forward_rounds(problem: Problem, config: LoopConfig, state: SearchState, log=print) -> SearchState:
    """Forward rounds until one says stop."""
    going = True
    while going:
        state, going = forward_round(problem, config, state, log)
    return state


def search(problem: Problem, config: LoopConfig, log=print) -> dict:
    """Greedy forward selection; returns baseline/final evaluations on all trajectories and the steps.
    Where the final fit on every trajectory takes a sensing effect to a bound of its range
    (_at_bound: a stand-in), the search goes on again from the round that accepted it, without it."""
    t0 = time.perf_counter()
    state = start(problem, config, log)
    while True:
        state = forward_rounds(problem, config, state, log)
        state = backward.backward_checks(problem, config, state, log)
        final = state.all_current
        out = finalize(problem, config, state.current, state.baseline_search, state.idx, log, baseline=state.all_base,
                       final=final if final is not None and final.effects == state.current.effects else None)
        again = backward.stand_in_restart(problem, state, out, log)
        if again is None:
            break
        state, t0 = again, time.perf_counter()
    log(f"[sysid] search + final took {time.perf_counter() - t0:.0f} s")
    return {**out, "steps": list(state.steps), "search_idx": state.idx}


def finalize(problem: Problem, config: LoopConfig, current: Evaluation, baseline_search: Evaluation,
             idx: np.ndarray, log=print, baseline: Evaluation | None = None,
             final: Evaluation | None = None) -> dict:
    """Final numbers of the baseline and the selected effect set on every trajectory (the search
    may have used a subset); `baseline`, `final`: those already evaluated on all of them."""
    n_all = problem.traj.n_trajectories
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
