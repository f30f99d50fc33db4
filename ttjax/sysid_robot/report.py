"""What the identification found, written down: servo_model.json (the rally env loads it), report.json
and one residual PNG per joint (before: the default surrogate, after: the fit, held out), all into a
temporary folder first, moved into place whole."""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ttjax.robot.limits import JOINT_NAMES
from ttjax.robot.servo import save_servo_model
from ttjax.runs import plt, save_figure, write_json
from ttjax.sysid_robot import model as M
from ttjax.sysid_robot import select as S
from ttjax.sysid_robot import single as SJ

PLOT_WINDOWS = 48


def rmse(sse: np.ndarray, ticks: np.ndarray) -> np.ndarray:
    """(E, 8) per-episode SSE -> (8,) pooled RMSE per tick."""
    return np.sqrt(sse.sum(0) / max(int(ticks.sum()), 1))


def _errors(ev, ticks) -> dict:
    get = (lambda k: ev[k]) if isinstance(ev, dict) else (lambda k: getattr(ev, k))  # noqa: E731
    return {"q": rmse(get("holdout_q"), ticks), "qd": rmse(get("holdout_qd"), ticks),
            "objective": rmse(get("holdout"), ticks)}


def _joint_entry(j: int, ident, errs: dict) -> dict:
    p, fin, d = ident.params, ident.final, ident.default_theta
    terms = [t for k, t in enumerate(S.TERMS) if fin.terms[j, k]]
    wn = 0.0 if p.wn_radps is None else float(p.wn_radps[j])
    fitted = {"tau_s": float(p.tau_s[j]), "delay_s": float(p.delay_s[j]), "delay_spread_s": float(p.delay_spread_s[j]),
              "qd_max": float(p.qd_max[j]), "qdd_max": float(p.qdd_max[j]),
              "wn_radps": wn or None, "damping_ratio": float(p.tau_s[j]) * wn / 2 if wn else None}
    entry = {"terms": terms, "fitted": fitted,
             "default": {"tau_s": float(d[j, M.TAU]), "delay_s": 0.0, "qd_max": float(d[j, M.VMAX]),
                         "qdd_max": float(d[j, M.AMAX])},
             "holdout_rmse": {k: {m: float(v[m][j]) for m in ("q", "qd")} for k, v in errs.items()},
             "final_over_default": {m: float(errs["final"][m][j] / max(errs["default"][m][j], 1e-30)) for m in ("q", "qd")}}
    sj = getattr(ident, "single", None)
    if sj is not None:
        rec = {"own_windows": int(sj["own_windows"][j]), "episodes": int(sj["episodes"][j]), "tested": bool(sj["tested"][j]),
               "passed": bool(sj["taken"][j]), "kept": bool(sj.get("kept", sj["taken"])[j])}
        if sj["taken"][j] and "all_windows_z" in sj:
            rec["all_windows"] = {"paired_z": float(sj["all_windows_z"][j]), "relative_gain": float(sj["all_windows_gain"][j]),
                                  "refused": bool(sj["refused"][j])}
        if sj["tested"][j]:
            f1, f2 = sj["first_order"][j], sj["second_order"][j]
            rec.update(paired_z=float(sj["z"][j]), relative_gain=float(sj["gain"][j]),
                       first_order={"tau_s": float(f1[M.TAU]), "delay_s": float(f1[M.DELAY])},
                       second_order={"tau_s": float(f2[M.TAU]), "wn_radps": float(f2[M.WN]), "delay_s": float(f2[M.DELAY]),
                                     "damping_ratio": float(f2[M.TAU] * f2[M.WN] / 2)})
        entry["single_joint_second_order"] = rec
    cp = getattr(ident, "coupled", None)
    if cp is not None and "p" in cp:
        entry["coupled"] = {"fitted": bool(cp["fitted"][j]), "own_windows": int(cp["own_windows"][j]),
                            "delay_s": float(cp["delay_s"][j]), "kp_scale": float(cp["kp_scale"][j]),
                            "c_scale": float(cp["c_scale"][j]), "slew_qdd_max": float(cp["slew_qdd_max"][j]),
                            "delay_s_folds": [float(v) for v in cp["p_folds"][:, j, 2]], "servo_dt_s": float(cp["servo_dt_s"]),
                            "holdout_rmse_own_windows": {m: float(cp["holdout_own"][m][j]) for m in ("q", "qd")},
                            "holdout_rmse_all_windows": {m: float(cp["holdout_all"][m][j]) for m in ("q", "qd")},
                            "all_windows_q_over_default": float(cp["holdout_all"]["q"][j]
                                                                / max(errs["default"]["q"][j], 1e-30))}
    sp = ident.spread
    if sp["informative"][:, j].any():
        e = sp["per_episode_s"][sp["informative"][:, j], j]
        entry["delay_per_episode"] = {"episodes": int(len(e)), "mean_s": float(e.mean()) if len(e) else None,
                                      "sd_s": float(e.std(ddof=1)) if len(e) > 1 else 0.0,
                                      "noise_sd_s": float(np.sqrt(sp["var_noise_s2"][j])),
                                      "f_ratio": float(sp["f_ratio"][j]), "p_value": float(sp["p_value"][j]),
                                      "spread_kept": bool(sp["kept"][j])}
    return entry


def build(ident, extra: dict) -> dict:
    """report.json's content."""
    ctx, w = ident.ctx, ident.ctx.windows
    ticks = ident.final.ticks
    errs = {"default": _errors(ident.before, ticks), "first_order_with_delay": _errors(ident.base, ticks),
            "final": _errors(ident.final, ticks)}
    per_joint = {name: _joint_entry(j, ident, errs) for j, name in enumerate(JOINT_NAMES)}
    ratio = np.array([per_joint[n]["final_over_default"]["q"] for n in JOINT_NAMES])
    return {
        "log": {"source": ident.source, "episodes": int(w.n_episodes), "tick_s": w.dt_s,
                "windows": int(len(w.episode)), "window_s": w.length * w.dt_s, "history_s": w.history * w.dt_s},
        "method": {
            "error": "open loop over back-to-back windows of each episode, from the measured q, qd (and the velocity's "
                     "central-difference rate for a second-order joint) at the window's first tick, driven by the "
                     "logged commands (with the history before the window for the delay); RMSE per tick of q (m, rad) "
                     "and qd (m/s, rad/s); the fit's objective is qd error^2 + (q error / half a window)^2",
            "holdout": f"{ctx.weights.shape[0] - 1}-fold cross-validation by episode (seed in 'applied'); 'default' is "
                       "ttjax/data/servo_params.json's surrogate, not fitted, on every episode",
            "test": f"per joint, paired over episodes: z of the mean log ratio of held-out MSE (floor "
                    f"({S.EPS_FRACTION:g} qd_max)^2) > {S.SIGNIFICANCE_Z:g} and held-out RMSE cut > "
                    f"{S.MIN_RELATIVE_GAIN:.0%}; time constant and delay always fitted, forward selection over "
                    f"{list(S.TERMS)}; a limit is a candidate only "
                    f"where the fitted surrogate goes {S.LIMIT_SLACK:.0%} past the measured speed/acceleration",
            "single_joint": "then, per joint, on its single-joint windows only (no other joint commanded over "
                            f"{SJ.QUIET_FRACTION:g} x its speed limit over the window and its history, the joint over "
                            f"{SJ.EXCITED_FRACTION:g} x and up to {SJ.LINEAR_FRACTION:g} x), with at least {SJ.MIN_EPISODES} such episodes in two folds: first "
                            "order + delay against second order + delay, both fitted there, the same paired test held out "
                            "by episode; where it passes, the joint's time constant, natural frequency and delay are the "
                            "second-order fit on its single-joint windows (lag told apart from delay where the chain's "
                            "coupling does not enter), unless that raises the joint's pooled held-out RMSE on all windows "
                            f"by over {S.MIN_RELATIVE_GAIN:.0%}: then it is refused and the selection's fit stays "
                            "(its single-joint values are still reported)",
            "delay_spread": "per-episode delays (the fit with only the delay moved), noise from the episodes' halves, "
                            "kept where the F test of between-episode over noise variance has p < 0.01",
            **({"coupled": "--coupled: all joints at once on the single-joint windows (each joint's residual on its own), "
                           "v'' = M(q0)^-1 (Kp (u - v) - C v') with the MJCF's M at each window's first pose, u the delayed "
                           "command slew-limited and clipped to the selection's speed limit; per joint kp, C (x the "
                           "MJCF's kp, kv), delay, slew limit (x qdd_max); held out by the same folds; reported only "
                           "(ttjax.sysid_robot.coupled)"} if getattr(ident, "coupled", None) else {})},
        "units": {"q": "m (gantry), rad (arm)", "qd": "m/s, rad/s", "tau_s": "s", "delay_s": "s",
                  "qd_max": "m/s, rad/s", "qdd_max": "m/s^2, rad/s^2", "wn_radps": "rad/s"},
        "per_joint": per_joint,
        "summary": {"terms": {n: per_joint[n]["terms"] for n in JOINT_NAMES},
                    "final_over_default_q_max": float(ratio.max()), "final_over_default_q_median": float(np.median(ratio))},
        "selection": ident.rounds,
        "applied": {**extra, "wall_time_s": ident.wall_time_s},
    }


def _plot_joint(j: int, name: str, t_ms, before, after, out: Path) -> str:
    pyplot = plt()
    fig, axes = pyplot.subplots(1, 2, figsize=(9, 3.2), sharey=True)
    for ax, sim, label in ((axes[0], before, "before: default surrogate"), (axes[1], after, "after: fit, held out")):
        r = sim[:, :, j]
        ax.plot(t_ms, r[:PLOT_WINDOWS].T, lw=0.5, alpha=0.4, color="tab:blue")
        ax.plot(t_ms, np.sqrt(np.mean(r ** 2, axis=0)), lw=2, color="k", label="RMS over windows")
        ax.set_title(f"{name} {label}", fontsize=9)
        ax.set_xlabel("time in open-loop window (ms)")
        ax.axhline(0, color="grey", lw=0.5)
    axes[0].set_ylabel("qd residual, model - measured (m/s or rad/s)")
    axes[1].legend(fontsize=8)
    path = out / f"residual_{name}.png"
    save_figure(fig, path, dpi=90)
    return path.name


def plots(ident, out: Path) -> list[str]:
    """residual_<joint>.png: qd residual over the window, default surrogate vs the fit (held-out folds)."""
    w = ident.ctx.windows
    t_ms = (np.arange(w.length) + 1) * w.dt_s * 1e3
    before, after = ident.before["residual_qd"], ident.final.residual_qd
    return [_plot_joint(j, name, t_ms, before, after, out) for j, name in enumerate(JOINT_NAMES)]


def write(out_dir: str | Path, ident, extra: dict) -> dict:
    """Write servo_model.json, report.json and the PNGs; the folder appears complete or not at all."""
    from ttjax.robot.limits import default_limits

    out_dir = Path(out_dir)
    report = build(ident, extra)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        report["plots"] = plots(ident, tmp)
        save_servo_model(tmp / "servo_model.json", ident.params, default_limits(), provenance={
            "how": f"ttjax sysid-robot on {ident.source}", "terms": report["summary"]["terms"],
            "holdout_rmse_q_final_over_default": {n: report["per_joint"][n]["final_over_default"]["q"]
                                                  for n in JOINT_NAMES},
            "made": extra.get("made")})
        write_json(tmp / "report.json", report)
        if out_dir.exists():
            for f in tmp.iterdir():
                os.replace(f, out_dir / f.name)
            tmp.rmdir()
        else:
            os.replace(tmp, out_dir)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report
