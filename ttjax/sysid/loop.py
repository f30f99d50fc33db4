"""Diagnose and extend: from the i-S2R ball, add the candidate effect that most lowers the held-out
and forecast error, while it does so significantly; stop at the noise floor or when nothing helps.

Held-out error: k-fold cross-validation over trajectories for the shared parameters.
Forecast error: a held-out trajectory's own quantities fitted on its part before the
first bounce, the rest (across the impact) predicted. All candidates, folds and
forecasts of a round are one batch of independent problems for `fit.Fitter`.

This module gathers the search's public names (and the helpers tests and diagnostics call); each
lives in a module of one job (docs/sysid.md, "The search, round by round"):
  problem       LoopConfig, Problem, prepare: the knobs, data and compiled fitter
  evaluation    Evaluation, evaluate: a batch of effect sets fitted, cross-validated and forecast
  starts        where fits start: own quantities, spin restarts, a set on every trajectory
  search_state  SearchState: what a round takes and returns
  candidates    a forward round's candidates, their screen and selection fits
  accept        the acceptance rule, stand-ins at a bound, the near-significance test on all
  last_resort   the round of the explanations of last resort
  backward      the backward checks (_prune, _recheck_on_all) and the stand-in restart
  records       the report's step records
  rounds        the rounds in order: search, finalize
"""

from __future__ import annotations

from ttjax.sysid import effects as E  # noqa: F401
from ttjax.sysid.accept import (AT_BOUND, _at_bound, _compare, _paired, _passes, _simplest,  # noqa: F401
                                choose, confirm_on_all, near_significant, score)
from ttjax.sysid.backward import (PRUNE_SCREEN, RECHECK_FAILED_FIT, RECHECK_Z, _confirmed_on_all,  # noqa: F401
                                  _drops, _prune, _recheck_on_all, _reduced_sets, backward_checks, stand_in_restart)
from ttjax.sysid.candidates import (Screen, _candidates, _new_shared, _refit_from_early_states,  # noqa: F401
                                    _refit_from_probes, _screen_again, _stalled, round_names, screen, select_fits)
from ttjax.sysid.evaluation import (Evaluation, _flight_frames, _scatter_prior, _spin_axis_prior,  # noqa: F401
                                    _spin_prior, _sse, _warm, evaluate)
from ttjax.sysid.problem import (FIT_STEP_COARSE_S, FIT_STEP_FINE_BUDGET_S, FIT_STEP_FINE_S,  # noqa: F401
                                 LoopConfig, Problem, _FITTERS, _fitter, auto_fit_step, contacts_per_step,
                                 initial_states, prepare, use_compilation_cache)
from ttjax.sysid.records import _check_record, _mark_removed, _step_record  # noqa: F401
from ttjax.sysid.rounds import finalize, forward_round, forward_rounds, search  # noqa: F401
from ttjax.sysid.search_state import SearchState, on_all, start  # noqa: F401
from ttjax.sysid.starts import (BOUNCE_SLIP_SCALES, _bounce_starts, _bounce_velocities, _on_all,  # noqa: F401
                                _own_quantities, _reset_warm, _robust, _spin_meets_bounce, _spin_multistart, _spread)
