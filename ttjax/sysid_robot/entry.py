"""`ttjax sysid-robot`'s whole pipeline on one file, as a function (the CLI and `ttjax isr2`'s
identification step call it): read the joint log, identify the servo surrogate
(ttjax.sysid_robot.identify, unchanged), write the report folder; optionally score an earlier fit
(a servo_model.json) on the same windows, so an iteration can say whether the refit beats it.
"""

from __future__ import annotations

import datetime
import time
from pathlib import Path

import numpy as np

from ttjax.errors import InputError


def theta_of(params, limits) -> tuple[np.ndarray, np.ndarray]:
    """(theta (8, 5), second (8,)) of fixed ServoParams in ttjax.sysid_robot.model's PARAMS order."""
    from ttjax.sysid_robot import model as M

    n = len(np.asarray(limits.qd_max))
    get = lambda x, d: np.broadcast_to(np.asarray(d if x is None else x, np.float32), (n,))  # noqa: E731
    wn = get(params.wn_radps, 0.0)
    theta = np.zeros((n, len(M.PARAMS)), np.float32)
    theta[:, M.TAU] = get(params.tau_s, 0.0)
    theta[:, M.DELAY] = get(params.delay_s, 0.0)
    theta[:, M.WN] = np.where(wn > 0, wn, 60.0)
    theta[:, M.VMAX] = get(params.qd_max, limits.qd_max)
    theta[:, M.AMAX] = get(params.qdd_max, limits.qdd_max)
    return theta, wn > 0


def score_params(ident, params) -> dict:
    """Held-out-style RMSE per joint (q, qd) of fixed `params` on the windows of `ident` (no fit)."""
    from ttjax.robot.limits import JOINT_NAMES, default_limits
    from ttjax.sysid_robot import report, select

    theta, second = theta_of(params, default_limits())
    ev = select.errors_of(theta, second, ident.ctx)
    err = report._errors(ev, ident.final.ticks)
    return {m: {n: float(err[m][j]) for j, n in enumerate(JOINT_NAMES)} for m in ("q", "qd")}


def loaded_summary(rep: dict) -> list[str]:
    """The printed lines of what servo_model.json holds, per joint: its delay (and spread), the first-order time
    constant of its step response at the reference pose, its held-out q RMSE over the default surrogate's."""
    fmt = rep["summary"]["loaded_model"]["format"]
    lines = [f"[sysid-robot] servo_model.json: {'the coupled model (format 2)' if fmt == 2 else 'the per-joint surrogate (format 1)'}"]
    for name, pj in rep["per_joint"].items():
        lm = pj["loaded_model"]
        tau = "-" if lm["step_tau_s"] is None else f"{lm['step_tau_s'] * 1e3:6.2f}"
        lines.append(f"[sysid-robot]   {name:8s} delay {lm['delay_s'] * 1e3:6.2f} ms (spread {lm['delay_spread_s'] * 1e3:.2f}), "
                     f"step tau {tau} ms, held-out q RMSE / default {lm['holdout_q_over_default']:.3f}")
    return lines


def identify_file(data, out_dir, *, folds: int = 4, seed: int = 0, window_s: float | None = None,
                  previous: str | Path | None = None, progress=print, coupled: bool = False,
                  servo_dt_s: float = 0.0) -> dict:
    """Fit the servo surrogate to the joint log CSV `data`; write servo_model.json, report.json and
    the residual PNGs into `out_dir` (whole); returns report.json's content. `previous`: an
    earlier servo_model.json, scored on the same windows (report['previous_fit'], not written to
    report.json; the fit itself starts from its own grid, not from it). coupled: also the coupled fit
    (ttjax.sysid_robot.coupled; report.json's `coupled`; servo_model.json is then that model, format 2, and the
    per-joint surrogate servo_model_per_joint.json), servo_dt_s its velocity sample's servo step. InputError on bad input."""
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.sysid_robot import identify, report
    from ttjax.sysid_robot.windows import WINDOW_S

    window_s = WINDOW_S if window_s is None else float(window_s)
    if not 0.0 <= servo_dt_s <= 0.02:
        raise InputError(f"must be between 0 and 0.02 s, got {servo_dt_s:g}", field="--servo-dt-s")
    if folds < 2:
        raise InputError(f"must be >= 2, got {folds}", field="--folds")
    if not 0.02 <= window_s <= 2.0:
        raise InputError(f"must be between 0.02 and 2 s, got {window_s:g}", field="--window-s")
    prev_params = None
    if previous:
        from ttjax.robot.servo import load_servo_params

        prev_params = load_servo_params(previous, coupled=False)
    t0 = time.perf_counter()
    log = read_joint_log(str(data))
    ident = identify.identify(log, folds=folds, seed=seed, window_s=window_s, progress=progress, coupled=coupled,
                              coupled_servo_dt_s=servo_dt_s)
    made = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    rep = report.write(Path(out_dir), ident, {"folds": folds, "seed": seed, "window_s": window_s, "made": made,
                                              **({"coupled": True, "servo_dt_s": servo_dt_s} if coupled else {}),
                                              "cpu_time_s": time.process_time()})
    s = rep["summary"]
    progress(f"[sysid-robot] terms {s['terms']}; held-out q RMSE fit / default: median "
             f"{s['final_over_default_q_median']:.3f}, worst joint {s['final_over_default_q_max']:.3f}; "
             f"{time.perf_counter() - t0:.0f} s")
    for line in loaded_summary(rep):
        progress(line)
    if prev_params is not None:
        rep["previous_fit"] = {"servo_model": str(previous), "rmse": score_params(ident, prev_params)}
    return rep
