"""The last-resort round: where the laws stop (nothing left, nothing lowers the error, or the rounds
are used), one round screens the explanations of last resort alone (Effect.last_resort: a scatter of
each event that no law carries), added to the current fit with its laws held; after one is taken the
laws are screened again. Each such round, and the laws' round after it, comes on top of max_rounds."""

from __future__ import annotations

from ttjax.sysid import effects as E
from ttjax.sysid.candidates import _candidates
from ttjax.sysid.search_state import SearchState


def open_round(state: SearchState, why: str, log=print) -> SearchState | None:
    """At a stop (`why`): the state whose next round screens the explanations of last resort, or None
    where none comes (this round was one, or none is left)."""
    left = [n for n in _candidates(state.current.effects) if n not in state.banned and E.EFFECTS[n].last_resort]
    if state.last_resort or not left:
        return None
    log(f"[sysid] round {state.round_no}: {why}; next, the explanations of last resort ({', '.join(left)}): "
        f"a scatter of each event that no law carries")
    return state.replace(last_resort=True, extra_rounds=state.extra_rounds + 2)


def stop_or_open(state: SearchState, why: str, log=print, say_stop: bool = True) -> tuple[SearchState, bool]:
    """(state, whether the search goes on) at a stop: on with a last-resort round where one comes,
    else it stops (and says why, with `say_stop`)."""
    opened = open_round(state, why, log)
    if opened is not None:
        return opened, True
    if say_stop:
        log(f"[sysid] round {state.round_no}: {why}: stop")
    return state, False


def past_max_rounds(state: SearchState, max_rounds: int) -> bool:
    """Whether the rounds are used: max_rounds and those the last-resort rounds added."""
    return state.round_no >= max_rounds + state.extra_rounds
