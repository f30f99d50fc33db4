"""A forward round's candidates: the effects that may join the current set, their screen (short fits
of every candidate, warm from the current optimum, restarted where they stall or where a contact law's
neutral value is a local minimum) and the selection fits of the few kept, cross-validated."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ttjax.sysid import effects as E
from ttjax.sysid.evaluation import Evaluation, _warm, evaluate
from ttjax.sysid.problem import LoopConfig, Problem
from ttjax.sysid.records import _step_record
from ttjax.sysid.search_state import SearchState
from ttjax.sysid.segment import bounce_friction
from ttjax.sysid.starts import _bounce_starts, _bounce_velocities, _reset_warm, _spin_meets_bounce, _spin_multistart


def _candidates(current: tuple[str, ...]) -> list[str]:
    """Effects not yet in, whose requirements are in and which free something new (spin_drag
    frees drag_coefficient's Kd, restitution_speed table_restitution's e0)."""
    free = {slot for name in current for slot in E.EFFECTS[name].slots}
    return [e.name for e in E.LIBRARY if e.name not in current and all(r in current for r in e.requires)
            and not set(e.slots) <= free]


def round_names(state: SearchState) -> list[str]:
    """The candidates of the next round: the laws, or in a last-resort round the explanations of last
    resort, less the stand-ins."""
    return [n for n in _candidates(state.current.effects)
            if n not in state.banned and E.EFFECTS[n].last_resort == state.last_resort]


@dataclasses.dataclass(frozen=True, eq=False)
class Screen:
    """A round's screened candidates: sets[i] = the current set + names[i], fitted as screened[i]."""

    names: list[str]
    sets: list[tuple[str, ...]]
    screened: list[Evaluation]
    order: list[int]            # best BIC first
    keep: list[int]             # those that go on to the selection fits
    frees_spin: list[int]       # candidates with spin starts from the bounces
    stalled: list[int]          # candidates screened again from the early-flight states


def _spin_starts(problem: Problem, config: LoopConfig, state: SearchState, sets: list, frees_spin: list[int],
                 log=print) -> tuple[np.ndarray, np.ndarray]:
    """A free spin that the bounce now feels (friction) starts from the current fit and from
    each bounce's reading of it; each trajectory's best start (given the current shared
    values) goes on. Returns the warm start (shared, local) of the candidates `frees_spin`."""
    current, idx = state.current, state.idx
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
    log(f"[sysid] round {state.round_no}: spin starts from the bounces: {moved} of {len(idx)} trajectories go on "
        f"from another start than their current spin (a bounce reading or zero) [{time.perf_counter() - t_ms:.0f} s]")
    return shared_ms, local_ms


def screen(problem: Problem, config: LoopConfig, state: SearchState, names: list[str], log=print) -> Screen:
    """Every candidate's screen-length fit from the current optimum (a last-resort round: added to the
    current fit as it stands, its scatter, if any, and the quantities fitted with it the second stage's
    start); the best few by BIC that lower the in-sample error are kept."""
    current, idx, last_resort = state.current, state.idx, state.last_resort
    sets = [current.effects + (name,) for name in names]
    warm = [_warm(current)] * len(sets)
    frees_spin = [i for i, st in enumerate(sets) if _spin_meets_bounce(st) and not _spin_meets_bounce(current.effects)]
    if frees_spin:
        start_ms = _spin_starts(problem, config, state, sets, frees_spin, log)
        for i in frees_spin:
            warm[i] = start_ms
    screened = evaluate(problem, sets, idx, config, warm=warm, cross_validate=False,
                        iterations=config.iterations_screen, fixed_laws=last_resort,
                        second_warm=[current.local] * len(sets) if last_resort else None)
    # A stalled candidate is screened again from the early-flight states, the better fit kept
    # (not an explanation of last resort: its laws stay the current fit's).
    stalled = [] if last_resort else _stalled(current, screened, sets, frees_spin)
    _refit_from_early_states(problem, config, current, screened, sets, stalled, idx)
    probed = [] if last_resort else _refit_from_probes(problem, config, current, screened, sets, idx)
    order = sorted(range(len(sets)), key=lambda i: screened[i].bic)
    log(f"[sysid] round {state.round_no} screen (in-sample rmse, best BIC first): "
        + ", ".join(f"{names[i]} {screened[i].rmse * 1e3:.1f} mm" for i in order)
        + (f" ({len(stalled)} stalled, screened again from the early-flight states)" if stalled else "")
        + (f" ({', '.join(names[i] for i in probed)} from their probe start)" if probed else ""))
    keep = [i for i in order[:config.screen_keep] if screened[i].rmse < current.rmse * (1 - 0.5 * config.min_relative_gain)]
    return Screen(names, sets, screened, order, keep, frees_spin, stalled)


def screened_out(state: SearchState, sc: Screen) -> list[dict]:
    """The records of the candidates the screen did not keep."""
    return [_step_record(sc.screened[i], state.current, state.round_no, sc.names[i], False, screened_out=True)
            for i in sc.order if i not in sc.keep]


def select_fits(problem: Problem, config: LoopConfig, state: SearchState, sc: Screen) -> list[Evaluation]:
    """The kept candidates' selection fits, cross-validated. They start from the better of their
    screened fit and one from the early-flight states (a wind the screen moved only part of the way);
    stalled candidates had theirs already, and the spin multistart's have starts of their own."""
    current, idx, last_resort = state.current, state.idx, state.last_resort
    screened = list(sc.screened)
    if not last_resort:
        _refit_from_early_states(problem, config, current, screened, sc.sets,
                                 [i for i in sc.keep if i not in sc.frees_spin + sc.stalled], idx)
    return evaluate(problem, [sc.sets[i] for i in sc.keep], idx, config,
                    warm=[_warm(current) if last_resort else _warm(screened[i]) for i in sc.keep],
                    iterations=config.iterations_select, fixed_laws=last_resort,
                    second_warm=[screened[i].local for i in sc.keep] if last_resort else None)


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
