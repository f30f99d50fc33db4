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


def identify(log: JointLog, folds: int = 4, seed: int = 0, window_s: float = W.WINDOW_S, progress=print,
             default_params: ServoParams | None = None, coupled: bool = False,
             coupled_servo_dt_s: float = 0.0) -> Identification:
    """Fit the servo surrogate to a joint log (see the package docstring); InputError on a bad log.
    coupled: also the coupled fit on the single-joint windows (ttjax.sysid_robot.coupled: the chain's
    mass matrix, the command slew; coupled_servo_dt_s: its qd sample's servo step), reported only; the
    surrogate is the same either way."""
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
    progress(f"[sysid-robot] delay spread between episodes (s): {np.round(spread['spread_s'], 4).tolist()}")
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    params = ServoParams(tau_s=f32(theta[:, M.TAU]), delay_s=f32(theta[:, M.DELAY]), delay_spread_s=f32(spread["spread_s"]),
                         qd_max=f32(np.where(terms[:, S.QD_MAX], theta[:, M.VMAX], default[:, M.VMAX])),
                         qdd_max=f32(np.where(terms[:, S.QDD_MAX], theta[:, M.AMAX], default[:, M.AMAX])),
                         wn_radps=f32(np.where(second, theta[:, M.WN], 0.0)) if second.any() else None)
    coupled_fit = None
    if coupled:
        from ttjax.sysid_robot import coupled as C

        coupled_fit = C.identify_coupled(ctx, SJ.own_windows(windows, default[:, M.VMAX]), final.theta, single,
                                         servo_dt_s=coupled_servo_dt_s, progress=progress)
    return Identification(params=params, default_theta=default, before=before, base=base, final=final, rounds=rounds,
                          spread=spread, ctx=ctx, wall_time_s=time.perf_counter() - t0, source=log.source,
                          single=single, coupled=coupled_fit)
