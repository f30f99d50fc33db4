"""The state of the effect search between its rounds (SearchState): a frozen value that each round
takes and returns, never changed in place. Its step records (dicts) are the report's rows; a later
check may still mark one (removed_in_round), and the state at a round's start (`history`) holds the
same records."""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ttjax.sysid.evaluation import Evaluation, evaluate
from ttjax.sysid.problem import LoopConfig, Problem
from ttjax.sysid.starts import _on_all


@dataclasses.dataclass(frozen=True, eq=False)
class SearchState:
    idx: np.ndarray                     # the search subset (sorted trajectory indices)
    current: Evaluation                 # the accepted set, on the subset
    baseline_search: Evaluation         # the starting model, on the subset
    steps: tuple[dict, ...] = ()        # the report's records, in order
    round_no: int = 0                   # the last round begun
    banned: tuple[str, ...] = ()        # stand-ins: not candidates again
    all_base: Evaluation | None = None      # the starting model on every trajectory, once a test needs it
    all_current: Evaluation | None = None   # the current set on every trajectory, once a test needs it
    last_resort: bool = False           # the next round screens the explanations of last resort alone
    extra_rounds: int = 0               # rounds past max_rounds: each last-resort round, and the laws' round after it
    history: tuple = ()                 # (round, the set it started from, the steps before it), one per round

    def replace(self, **changes) -> "SearchState":
        return dataclasses.replace(self, **changes)

    def add(self, *records: dict) -> "SearchState":
        return self.replace(steps=self.steps + tuple(records))

    def rounds_recorded(self) -> int:
        """How many distinct rounds the records name."""
        return len({s["round"] for s in self.steps})


def start(problem: Problem, config: LoopConfig, log=print) -> SearchState:
    """The search subset (drawn with config.seed + 1) and the starting model's fit on it."""
    n_all = problem.traj.n_trajectories
    rng = np.random.default_rng(config.seed + 1)
    idx = np.sort(rng.choice(n_all, min(n_all, config.search_trajectories), replace=False))
    t0 = time.perf_counter()
    current = evaluate(problem, [()], idx, config)[0]
    log(f"[sysid] baseline on {len(idx)} trajectories: rmse {current.rmse:.4f} m, held-out "
        f"{current.holdout_rmse:.4f} m, forecast {current.forecast_rmse:.4f} m (noise floor "
        f"{problem.seg.noise_floor_m:.4f} m) [{time.perf_counter() - t0:.0f} s]")
    return SearchState(idx=idx, current=current, baseline_search=current)


def on_all(problem: Problem, config: LoopConfig, state: SearchState, log=print) -> SearchState:
    """The state with all_base and all_current (the current set) fitted on every trajectory where not
    done yet."""
    all_base, all_current = state.all_base, state.all_current
    if all_base is None:
        all_base = evaluate(problem, [()], np.arange(problem.traj.n_trajectories), config)[0]
    if all_current is None or all_current.effects != state.current.effects:
        all_current = _on_all(problem, config, state.current, all_base.local, state.idx, log)
    return state.replace(all_base=all_base, all_current=all_current)
