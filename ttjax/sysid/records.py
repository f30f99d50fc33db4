"""The search's report: the records (dicts) of its steps, one per candidate tried in a forward round
(_step_record) and one per simpler set held against the current one in a backward check
(_check_record), as report.json lists them; and the log lines that go with them."""

from __future__ import annotations

import numpy as np

from ttjax.sysid import effects as E
from ttjax.sysid.evaluation import Evaluation


def _step_record(ev: Evaluation, base: Evaluation, round_no: int, effect: str, accepted: bool, **extra) -> dict:
    rec = {"effect": effect, "holdout_rmse_m": ev.holdout_rmse, "forecast_rmse_m": ev.forecast_rmse,
           "accepted": accepted, "round": round_no, "kind": E.EFFECTS[effect].kind, "rmse_m": ev.rmse,
           "n_params": ev.n_params, "delta_bic": ev.bic - base.bic}
    rec.update(extra)
    return rec


def _check_record(effect: str, round_no: int, check: str, reduced: tuple[str, ...], ev: Evaluation,
                  base: Evaluation | None, removed: bool, scores: tuple | None = None) -> dict:
    """A step of the backward checks: `check` says which simpler set (`reduced`, fitted as `ev`) the
    effect was held against; `scores` (z, gain, z_fc, gain_fc) where it was cross-validated."""
    rec = {"effect": effect, "round": round_no, "kind": E.EFFECTS[effect].kind, "check": check, "set": list(reduced),
           "holdout_rmse_m": ev.holdout_rmse, "forecast_rmse_m": ev.forecast_rmse, "rmse_m": ev.rmse,
           "accepted": False, "removed": bool(removed)}
    if scores is None:
        rec["screened_out"] = True
    else:
        rec.update(n_params=ev.n_params, delta_bic=ev.bic - base.bic, paired_z=scores[0], relative_gain=scores[1],
                   forecast_paired_z=scores[2], forecast_relative_gain=scores[3])
    return rec


def _mark_removed(steps: list[dict], gone: set[str], round_no: int) -> None:
    """The forward steps that accepted the effects a backward check took out say in which round."""
    for rec in steps:
        if rec.get("accepted") and rec["effect"] in gone:
            rec["removed_in_round"] = round_no


def round_records(current: Evaluation, round_no: int, names: list[str], scored: list, choice, at_bound: set,
                  confirmed: dict, log=print) -> list[dict]:
    """The records of a round's cross-validated candidates (`scored`: accept.score's tuples), the
    accepted one (`choice`) marked, and their log lines."""
    out = []
    for i, ev, z, gain, significant, z_fc, gain_fc in scored:
        extra = {"on_all_trajectories": confirmed[names[i]]} if names[i] in confirmed else {}
        if i in at_bound:
            extra["at_bound"] = True
        out.append(_step_record(ev, current, round_no, names[i], choice is not None and i == choice[0],
                                paired_z=z, relative_gain=gain, forecast_paired_z=z_fc,
                                forecast_relative_gain=gain_fc, significant=significant, **extra))
        log(f"[sysid] round {round_no}: {names[i]:<18} held-out {ev.holdout_rmse:.4f} forecast "
            f"{ev.forecast_rmse:.4f} gain {gain:+.3f} z {z:.1f} forecast gain {gain_fc:+.3f} z {z_fc:.1f} dBIC {ev.bic - current.bic:.0f}"
            f"{'  (at a bound of its range: a stand-in, not taken)' if i in at_bound else ''}"
            f"{'  <- accepted' if choice is not None and i == choice[0] else ''}")
    return out


def stand_in_records(steps: tuple[dict, ...], final: Evaluation, stand_ins: list[str], round_no: int) -> list[dict]:
    """For each stand-in (a sensing effect at a bound of its range on every trajectory), a copy of the
    record that accepted it, marked as not accepted there and taken out in `round_no`."""
    out = []
    for effect in stand_ins:
        sl = [E.SHARED_INDEX[x] for x in E.EFFECTS[effect].slots if x in E.SHARED_INDEX]
        rec = next(s for s in steps if s.get("accepted") and s["effect"] == effect)
        out.append({**rec, "accepted": False, "at_bound_on_all": True, "removed_in_round": round_no,
                    "values_on_all": [np.asarray(final.shared[x]).tolist() for x in sl]})
    return out
