"""What the identification found, written down: servo_model.json (the rally env loads it: the per-joint
surrogate, format 1, or with --coupled the coupled model, format 2, the per-joint one then in
servo_model_per_joint.json), report.json and one residual PNG per joint (before: the default surrogate, after: the fit, held out), all into a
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
    entry["loaded_model"] = _loaded_entry(j, ident, errs)
    if ident.spread["informative"][:, j].any():
        entry["delay_per_episode"] = _spread_entry(ident.spread, j)
    if cp is not None and "spread" in cp and cp["spread"]["informative"][:, j].any():
        entry["coupled"]["delay_per_episode"] = _spread_entry(cp["spread"], j)
    return entry


def _spread_entry(sp: dict, j: int) -> dict:
    e = sp["per_episode_s"][sp["informative"][:, j], j]
    return {"episodes": int(len(e)), "mean_s": float(e.mean()) if len(e) else None,
            "sd_s": float(e.std(ddof=1)) if len(e) > 1 else 0.0, "noise_sd_s": float(np.sqrt(sp["var_noise_s2"][j])),
            "f_ratio": float(sp["f_ratio"][j]), "p_value": float(sp["p_value"][j]),
            "spread_s_before_acceptance": float(sp["spread_unaccepted_s"][j]),
            "heldout_other_half_z": float(sp["heldout_z"][j]), "heldout_other_half_gain": float(sp["heldout_gain"][j]),
            "spread_kept": bool(sp["kept"][j]), "spread_s": float(sp["spread_s"][j])}


def _loaded_entry(j: int, ident, errs: dict) -> dict:
    """What servo_model.json holds for joint j and how it scores: the coupled model (format 2) where the coupled
    fit ran on every joint, else the per-joint surrogate (format 1): its delay, the first-order time constant of
    its own step response at the reference pose, its held-out q RMSE over the default surrogate's (the coupled
    model as the env steps it, on all windows)."""
    name = JOINT_NAMES[j]
    ld = getattr(ident, "loaded", None)
    if ld is not None:
        p = ld["params"]
        return {"format": 2, "delay_s": float(p.delay_s[j]), "delay_spread_s": float(p.delay_spread_s[j]),
                "kp": float(p.kp[j]), "c": float(p.c[j]), "slew_qdd_max": float(p.slew_qdd_max[j]),
                "qd_max": float(p.qd_max[j]), "step_tau_s": ld["step"][name]["tau_s"],
                "step_dead_s": ld["step"][name]["dead_s"], "holdout_rmse_q": float(ld["holdout_q"][j]),
                "holdout_q_over_default": float(ld["holdout_q_over_default"][j])}
    st = (getattr(ident, "per_joint_steps", None) or {}).get(name, {})
    return {"format": 1, "delay_s": float(ident.params.delay_s[j]), "delay_spread_s": float(ident.params.delay_spread_s[j]),
            "step_tau_s": st.get("tau_s"), "step_dead_s": st.get("dead_s"), "holdout_rmse_q": float(errs["final"]["q"][j]),
            "holdout_q_over_default": float(errs["final"]["q"][j] / max(errs["default"]["q"][j], 1e-30))}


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
            "delay_spread": "per-episode delays (the fit with only the delay moved; with --coupled the coupled fit's on "
                            "each joint's own windows), noise from the episodes' halves; kept where the held-out error "
                            "earns it: each half predicted with the delay of the episode's other half beats the pooled "
                            f"delay, paired over episodes, z > {S.SIGNIFICANCE_Z:g} and RMSE cut > {S.MIN_RELATIVE_GAIN:.0%}, "
                            "and the F test of between-episode over noise variance has p < 0.01 (ttjax.sysid_robot.spread)",
            **({"coupled": "--coupled: all joints at once on the single-joint windows (each joint's residual on its own), "
                           "v'' = M(q0)^-1 (Kp (u - v) - C v') with the MJCF's M at each window's first pose, u the delayed "
                           "command slew-limited and clipped to the selection's speed limit; per joint kp, C (x the "
                           "MJCF's kp, kv), delay, slew limit (x qdd_max); held out by the same folds (ttjax.sysid_robot.coupled); "
                           "servo_model.json is this model (format 2), per_joint.*.loaded_model scores it as the env "
                           "steps it (ttjax.sysid_robot.loaded: M(q) at each step's pose)"} if getattr(ident, "coupled", None) else {})},
        "units": {"q": "m (gantry), rad (arm)", "qd": "m/s, rad/s", "tau_s": "s", "delay_s": "s",
                  "qd_max": "m/s, rad/s", "qdd_max": "m/s^2, rad/s^2", "wn_radps": "rad/s"},
        "per_joint": per_joint,
        "summary": {"terms": {n: per_joint[n]["terms"] for n in JOINT_NAMES},
                    "final_over_default_q_max": float(ratio.max()), "final_over_default_q_median": float(np.median(ratio)),
                    "loaded_model": {"format": per_joint[JOINT_NAMES[0]]["loaded_model"]["format"],
                                     "holdout_q_over_default_max": max(per_joint[n]["loaded_model"]["holdout_q_over_default"]
                                                                       for n in JOINT_NAMES)}},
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


def _save_coupled(path: Path, ident, report: dict, extra: dict) -> None:
    """servo_model.json format 2: the coupled fit as the env loads it, with what it was fitted on and how it
    scored (reported per joint, not read)."""
    from ttjax.robot.servo import save_coupled_model

    cp = ident.coupled
    pj = report["per_joint"]
    per_joint = {n: {"kp_over_mjcf": float(cp["kp_scale"][j]), "c_over_mjcf_kv": float(cp["c_scale"][j]),
                     "delay_s_folds": [float(v) for v in cp["p_folds"][:, j, 2]],
                     "own_windows": int(cp["own_windows"][j]), "step_tau_s": pj[n]["loaded_model"]["step_tau_s"],
                     "holdout_q_over_default": pj[n]["loaded_model"]["holdout_q_over_default"]}
                 for j, n in enumerate(JOINT_NAMES)}
    save_coupled_model(path, ident.loaded["params"], provenance={
        "how": f"ttjax sysid-robot --coupled on {ident.source} (ttjax.sysid_robot.coupled: all joints at once on the "
               "single-joint windows, the MJCF's M at each window's first pose; the delays the profile's, the gains and "
               "slew refitted at them; qd_max the per-joint selection's speed clip; delay_spread_s: "
               + report["method"]["delay_spread"] + ")",
        "holdout": "held-out q RMSE on all windows over the default surrogate's, each window with its fold's fit, "
                   "stepped as the env steps this model (ttjax.sysid_robot.loaded)",
        "servo_dt_s": float(cp["servo_dt_s"]), "made": extra.get("made")}, per_joint_extra=per_joint)


def write(out_dir: str | Path, ident, extra: dict) -> dict:
    """Write servo_model.json, report.json and the PNGs; the folder appears complete or not at all."""
    from ttjax.robot.limits import default_limits

    out_dir = Path(out_dir)
    report = build(ident, extra)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        report["plots"] = plots(ident, tmp)
        per_joint_file = "servo_model.json" if getattr(ident, "loaded", None) is None else "servo_model_per_joint.json"
        save_servo_model(tmp / per_joint_file, ident.params, default_limits(), provenance={
            "how": f"ttjax sysid-robot on {ident.source}", "terms": report["summary"]["terms"],
            "holdout_rmse_q_final_over_default": {n: report["per_joint"][n]["final_over_default"]["q"]
                                                  for n in JOINT_NAMES},
            "made": extra.get("made")})
        if getattr(ident, "loaded", None) is not None:
            _save_coupled(tmp / "servo_model.json", ident, report, extra)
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
