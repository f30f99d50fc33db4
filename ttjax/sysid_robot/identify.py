"""The whole identification of one joint log: check, cut into windows, the default surrogate's errors,
forward selection of the terms, the delays' per-episode spread -> an Identification."""

from __future__ import annotations

import dataclasses
import time

import jax.numpy as jnp
import numpy as np

from ttjax.errors import InputError
from ttjax.robot.joint_log import JointLog
from ttjax.robot.limits import default_limits
from ttjax.robot.servo import ServoParams, load_servo_params
from ttjax.sysid_robot import model as M
from ttjax.sysid_robot import select as S
from ttjax.sysid_robot import single as SJ
from ttjax.sysid_robot import spread as SP
from ttjax.sysid_robot import windows as W


@dataclasses.dataclass
class Identification:
    """What `identify` found: the fitted ServoParams, the evaluations before (the default surrogate),
    base (first order with its time constant and delay fitted) and final, the selection's rounds, the delay
    spread test, the context (windows, folds) and the wall time."""
    params: ServoParams
    default_theta: np.ndarray
    before: dict
    base: S.Evaluation
    final: S.Evaluation
    rounds: list
    spread: dict
    ctx: S.Context
    wall_time_s: float
    source: str
    single: dict | None = None   # the second-order test on single-joint windows (ttjax.sysid_robot.single)
    coupled: dict | None = None  # the coupled fit on single-joint windows (ttjax.sysid_robot.coupled), if asked
    loaded: dict | None = None   # the coupled fit as the env loads and steps it (ttjax.sysid_robot.loaded.figures)
    per_joint_steps: dict | None = None   # the per-joint surrogate's step response at the reference pose


def identify(log: JointLog, folds: int = 4, seed: int = 0, window_s: float = W.WINDOW_S, progress=print,
             default_params: ServoParams | None = None, coupled: bool = False,
             coupled_servo_dt_s: float = 0.0) -> Identification:
    """Fit the servo surrogate to a joint log (see the package docstring); InputError on a bad log.
    coupled: also the coupled fit on the single-joint windows (ttjax.sysid_robot.coupled: the chain's
    mass matrix, the command slew; coupled_servo_dt_s: its qd sample's servo step) and its figures as the env
    steps it (ttjax.sysid_robot.loaded); the per-joint surrogate is the same either way."""
    t0 = time.perf_counter()
    limits = default_limits()
    default_params = default_params or load_servo_params()
    dt = W.check_log(log, np.asarray(limits.qd_max))
    windows = W.make_windows(log, dt, window_s, W.MAX_DELAY_S, min_windows=2 * folds)
    n_used = len(np.unique(windows.episode))
    if n_used < folds:
        raise InputError(f"{n_used} episodes long enough for a window, need at least --folds = {folds}", file=log.source)
    progress(f"[sysid-robot] {log.n_episodes} episodes, {int(log.n_ticks.sum())} ticks of {dt * 1e3:.2f} ms; "
             f"{len(windows.episode)} open-loop windows of {windows.length} ticks; {folds}-fold by episode")
    default = M.default_theta(np.asarray(default_params.tau_s), limits)
    ctx = S.make_context(windows, limits, default, folds, seed, W.MAX_DELAY_S, log=progress)
    before = S.errors_of(default, np.zeros(len(default), bool), ctx)
    final, base, rounds = S.forward_select(ctx, default[:, M.TAU])
    single = SJ.second_order_on_own_windows(final, ctx)
    final, single = SJ.apply(final, single, ctx)
    progress(f"[sysid-robot] second order on single-joint windows: episodes {single['episodes'].tolist()}, "
             f"z {np.round(single['z'], 1).tolist()}, gain {np.round(single['gain'], 3).tolist()}, "
             f"passed {single['taken'].astype(int).tolist()}; on all windows z "
             f"{np.round(single['all_windows_z'], 1).tolist()}, gain {np.round(single['all_windows_gain'], 3).tolist()}; "
             f"kept {single['kept'].astype(int).tolist()}")
    theta, terms = final.theta, final.terms
    second = terms[:, S.SECOND]
    spread = SP.episode_delays(theta, second, ctx)
    progress(f"[sysid-robot] delay spread between episodes (s): unaccepted {np.round(spread['spread_unaccepted_s'], 4).tolist()}, "
             f"F test p {np.round(spread['p_value'], 4).tolist()}, held out z {np.round(spread['heldout_z'], 1).tolist()}, "
             f"gain {np.round(spread['heldout_gain'], 3).tolist()}; kept {np.round(spread['spread_s'], 4).tolist()}")
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    params = ServoParams(tau_s=f32(theta[:, M.TAU]), delay_s=f32(theta[:, M.DELAY]), delay_spread_s=f32(spread["spread_s"]),
                         qd_max=f32(np.where(terms[:, S.QD_MAX], theta[:, M.VMAX], default[:, M.VMAX])),
                         qdd_max=f32(np.where(terms[:, S.QDD_MAX], theta[:, M.AMAX], default[:, M.AMAX])),
                         wn_radps=f32(np.where(second, theta[:, M.WN], 0.0)) if second.any() else None)
    coupled_fit = loaded_fit = None
    if coupled:
        from ttjax.sysid_robot import coupled as C
        from ttjax.sysid_robot import loaded as LD
        from ttjax.sysid_robot.report import rmse

        own = SJ.own_windows(windows, default[:, M.VMAX])
        coupled_fit = C.identify_coupled(ctx, own, final.theta, single, servo_dt_s=coupled_servo_dt_s, progress=progress)
        if "p" in coupled_fit and coupled_fit["fitted"].all():
            coupled_fit["spread"] = C.episode_delays(ctx, coupled_fit, own)
            sc = coupled_fit["spread"]
            progress(f"[sysid-robot] coupled fit's delay spread between episodes (s): unaccepted "
                     f"{np.round(sc['spread_unaccepted_s'], 4).tolist()}, F test p {np.round(sc['p_value'], 4).tolist()}, "
                     f"held out z {np.round(sc['heldout_z'], 1).tolist()}, gain {np.round(sc['heldout_gain'], 3).tolist()}; "
                     f"kept {np.round(sc['spread_s'], 4).tolist()}")
            loaded_fit = LD.figures(ctx, coupled_fit, coupled_fit["const"], sc["spread_s"],
                                    rmse(before["holdout_q"], final.ticks))
    return Identification(params=params, default_theta=default, before=before, base=base, final=final, rounds=rounds,
                          spread=spread, ctx=ctx, wall_time_s=time.perf_counter() - t0, source=log.source,
                          single=single, coupled=coupled_fit, loaded=loaded_fit,
                          per_joint_steps=per_joint_step_response(params, limits, windows.dt_s))


def per_joint_step_response(params: ServoParams, limits, dt_s: float) -> dict:
    """The per-joint surrogate's step response from rest at the reference pose (ttjax.sysid_robot.steps' commands,
    the mean delay) -> steps.step_time_constants' {joint: {"tau_s", "dead_s"}}."""
    from ttjax.robot import home_q
    from ttjax.sysid_robot import record, steps

    sc = steps.step_commands(limits, dt_s)
    log = record.surrogate_log(params.replace(delay_spread_s=None), limits, jnp.asarray(sc), home_q(), dt_s)
    return steps.step_time_constants(log, limits, dt_s)
