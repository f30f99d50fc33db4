"""The issue's bars for one `ttjax sysid-robot` run on logs whose hidden values are known
(experiments/bench/sysid_robot_logs.py wrote LOGS/joints.csv, steps.csv, hidden.json):

    python experiments/bench/sysid_robot_bars.py LOGS FIT [--json OUT.json]

- delay: the fitted delay_s against the hidden delay_ms (and, for reference, against the dead time of
  the first-order-plus-dead-time fit to the cell's own step response, which also holds the actuator's
  second-order lag);
- time constant: like with like, a first-order (plus dead time) fit to the cell's step response at the
  reference pose (ttjax.sysid_robot.steps, 2 % of the speed limit from rest at home) against the same fit
  to the fitted surrogate's response to the same commands (servo_model.json simulated from rest at home);
- tracking: report.json's held-out RMSE of the fit over the default surrogate's, per joint;
- and, per joint the single-joint test ran on, the same delay and step readings of its single-joint second-order
  fit (what the actuator was identified as, whether or not servo_model.json kept it);
- and, where the fit ran with --coupled, the same readings of the coupled fit (ttjax.sysid_robot.coupled: its
  delay, its own simulated step at home through the chain's mass matrix, its held-out q RMSE on all windows
  over the default surrogate's);
- and the bars for the loaded model, what servo_model.json holds and the rally env steps (`loaded`): with
  --coupled format 2, its step simulated here as the env steps it (ttjax.sysid_robot.loaded.step_response:
  ttjax.robot.servo.coupled_servo_step, M(q) of the MJCF at each step's pose), its held-out tracking
  report.json's per_joint.*.loaded_model (each window with its fold's fit, stepped the same way); without,
  the per-joint surrogate's rows above.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

BAR_DELAY, BAR_TAU, BAR_TRACK = 0.10, 0.10, 1.0 / 3.0


def bars(logs: Path, fit: Path) -> dict:
    import jax.numpy as jnp

    from ttjax.robot import JOINT_NAMES, default_limits, home_q
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.robot.servo import load_servo_params
    from ttjax.sysid_robot import record, steps

    hidden = json.loads((logs / "hidden.json").read_text())
    tick = hidden["tick_s"]
    lim = default_limits()
    per_joint_file = fit / "servo_model_per_joint.json"
    params = load_servo_params(per_joint_file if per_joint_file.is_file() else fit / "servo_model.json",
                               coupled=False).replace(delay_spread_s=None)
    loaded_params = load_servo_params(fit / "servo_model.json")
    report = json.loads((fit / "report.json").read_text())
    cell_steps = steps.step_time_constants(read_joint_log(logs / "steps.csv"), lim, tick)
    sc = steps.step_commands(lim, tick)
    surrogate_steps = steps.step_time_constants(record.surrogate_log(params, lim, jnp.asarray(sc), home_q(), tick),
                                                lim, tick)
    # The single-joint identification's own reading (report.json: the second order + delay fitted on each tested
    # joint's single-joint windows, whether or not the surrogate kept it), its step response simulated the same way.
    sj = {n: report["per_joint"][n].get("single_joint_second_order") or {} for n in JOINT_NAMES}
    tested = [bool(sj[n].get("second_order")) for n in JOINT_NAMES]
    sj_steps = None
    if any(tested):
        pick = lambda k, own: jnp.asarray([sj[n]["second_order"][k] if t else own[j]  # noqa: E731
                                           for j, (n, t) in enumerate(zip(JOINT_NAMES, tested))], jnp.float32)
        wn_own = params.wn_radps if params.wn_radps is not None else jnp.zeros(8)
        sj_params = params.replace(tau_s=pick("tau_s", params.tau_s), delay_s=pick("delay_s", params.delay_s),
                                   wn_radps=jnp.where(jnp.asarray(tested), pick("wn_radps", wn_own), wn_own))
        sj_steps = steps.step_time_constants(record.surrogate_log(sj_params, lim, jnp.asarray(sc), home_q(), tick),
                                             lim, tick)
    coupled = {n: report["per_joint"][n].get("coupled") for n in JOINT_NAMES}
    coupled_steps = None
    if all(coupled.values()):
        from ttjax.sysid_robot import coupled as C

        p = np.array([[np.log(coupled[n]["kp_scale"]), np.log(coupled[n]["c_scale"]), coupled[n]["delay_s"],
                       np.log(coupled[n]["slew_qdd_max"] / lim.qdd_max[j])] for j, n in enumerate(JOINT_NAMES)])
        coupled_steps = C.step_response(p, lim, params.qd_max, tick, coupled[JOINT_NAMES[0]].get("servo_dt_s", 0.0))
    loaded_steps = surrogate_steps
    if loaded_params.coupled:
        from ttjax.robot.inertia import default_chain_inertia
        from ttjax.sysid_robot import loaded as LD

        loaded_steps = LD.step_response(loaded_params, lim, default_chain_inertia(), tick)
    out = {}
    for j, name in enumerate(JOINT_NAMES):
        d_true = hidden["hidden"]["delay_ms"][j] * 1e-3
        d_fit = float(params.delay_s[j])
        c, s = cell_steps[name], surrogate_steps[name]
        pj = report["per_joint"][name]
        out[name] = {
            "delay_hidden_s": d_true, "delay_fit_s": d_fit, "delay_rel_err": d_fit / d_true - 1,
            "cell_step_dead_s": c["dead_s"], "fit_step_dead_s": s["dead_s"],
            "cell_step_tau_s": c["tau_s"], "fit_step_tau_s": s["tau_s"], "tau_rel_err": s["tau_s"] / c["tau_s"] - 1,
            "fit_tau_param_s": float(params.tau_s[j]), "terms": pj["terms"],
            "qd_max_fit": float(params.qd_max[j]), "qdd_max_fit": float(params.qdd_max[j]),
            "qd_max_hidden": float(hidden["hidden"].get("qd_limit_frac", [1.0] * 8)[j] * lim.qd_max[j]),
            "qdd_max_hidden": float(hidden["hidden"].get("qdd_limit_frac", [1.0] * 8)[j] * lim.qdd_max[j]),
            "track_q_ratio": pj["final_over_default"]["q"], "track_qd_ratio": pj["final_over_default"]["qd"],
            "single_joint_second_order": pj.get("single_joint_second_order")}
        if tested[j]:
            so = sj[name]["second_order"]
            out[name]["single_joint"] = {"delay_s": so["delay_s"], "delay_rel_err": so["delay_s"] / d_true - 1,
                                         "step_tau_s": sj_steps[name]["tau_s"],
                                         "step_tau_rel_err": sj_steps[name]["tau_s"] / c["tau_s"] - 1,
                                         "passed": sj[name].get("passed"), "kept": sj[name].get("kept")}
        if coupled_steps is not None:
            cp = coupled[name]
            out[name]["coupled"] = {"delay_s": cp["delay_s"], "delay_rel_err": cp["delay_s"] / d_true - 1,
                                    "step_tau_s": coupled_steps[name]["tau_s"],
                                    "step_tau_rel_err": coupled_steps[name]["tau_s"] / c["tau_s"] - 1,
                                    "track_q_ratio_all_windows": cp["all_windows_q_over_default"],
                                    "kp_scale": cp["kp_scale"], "c_scale": cp["c_scale"], "slew_qdd_max": cp["slew_qdd_max"],
                                    "kp_scale_hidden": hidden["hidden"].get("kp_scale", [None] * 8)[j]}
        lm = pj["loaded_model"]
        d_l = float(loaded_params.delay_s[j])
        out[name]["loaded"] = {"format": 2 if loaded_params.coupled else 1, "delay_s": d_l,
                               "delay_rel_err": d_l / d_true - 1, "delay_spread_s": float(loaded_params.delay_spread_s[j])
                               if loaded_params.delay_spread_s is not None else 0.0,
                               "step_tau_s": loaded_steps[name]["tau_s"], "cell_step_tau_s": c["tau_s"],
                               "step_tau_rel_err": loaded_steps[name]["tau_s"] / c["tau_s"] - 1,
                               "report_step_tau_s": lm["step_tau_s"], "track_q_ratio": lm["holdout_q_over_default"]}
    e = out.values()
    ld = [v["loaded"] for v in e]
    loaded_summary = {
        "format": ld[0]["format"],
        "delay_within_10pct": int(sum(abs(v["delay_rel_err"]) <= BAR_DELAY for v in ld)),
        "delay_rel_err_max": max(abs(v["delay_rel_err"]) for v in ld),
        "step_tau_within_10pct": int(sum(abs(v["step_tau_rel_err"]) <= BAR_TAU for v in ld)),
        "step_tau_rel_err_max": max(abs(v["step_tau_rel_err"]) for v in ld),
        "track_q_within_third": int(sum(v["track_q_ratio"] <= BAR_TRACK for v in ld)),
        "track_q_ratio_max": max(v["track_q_ratio"] for v in ld),
        "delay_spread_s_max": max(v["delay_spread_s"] for v in ld)}
    summary = {"loaded": loaded_summary,
        "delay_within_10pct": int(sum(abs(v["delay_rel_err"]) <= BAR_DELAY for v in e)),
        "delay_rel_err_max": max(abs(v["delay_rel_err"]) for v in e),
        "delay_abs_err_ms_mean": 1e3 * float(np.mean([v["delay_fit_s"] - v["delay_hidden_s"] for v in e])),
        "step_tau_within_10pct": int(sum(abs(v["tau_rel_err"]) <= BAR_TAU for v in e)),
        "step_tau_rel_err_max": max(abs(v["tau_rel_err"]) for v in e),
        "track_q_ratio_max": max(v["track_q_ratio"] for v in e),
        "track_q_within_third": int(sum(v["track_q_ratio"] <= BAR_TRACK for v in e)),
        "track_qd_ratio_max": max(v["track_qd_ratio"] for v in e)}
    own = [v["single_joint"] for v in e if "single_joint" in v]
    if own:
        summary["single_joint_identified"] = {
            "joints": len(own), "delay_within_10pct": int(sum(abs(v["delay_rel_err"]) <= BAR_DELAY for v in own)),
            "step_tau_within_10pct": int(sum(abs(v["step_tau_rel_err"]) <= BAR_TAU for v in own))}
    cpl = [v["coupled"] for v in e if "coupled" in v]
    if cpl:
        summary["coupled"] = {
            "delay_within_10pct": int(sum(abs(v["delay_rel_err"]) <= BAR_DELAY for v in cpl)),
            "delay_rel_err_max": max(abs(v["delay_rel_err"]) for v in cpl),
            "step_tau_within_10pct": int(sum(abs(v["step_tau_rel_err"]) <= BAR_TAU for v in cpl)),
            "step_tau_rel_err_max": max(abs(v["step_tau_rel_err"]) for v in cpl),
            "track_q_within_third_all_windows": int(sum(v["track_q_ratio_all_windows"] <= BAR_TRACK for v in cpl))}
    return {"logs": logs.name, "fit": fit.name,  # folder names: no machine path in a committed JSON
            "source": hidden.get("source", "cell"), "per_joint": out,
            "summary": summary}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("logs", type=Path)
    ap.add_argument("fit", type=Path)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    res = bars(args.logs, args.fit)
    for name, v in res["per_joint"].items():
        o = v["loaded"]
        print(f"{name:9s} LOADED (format {o['format']}): delay {o['delay_s'] * 1e3:6.2f} ms ({o['delay_rel_err']:+.1%}; "
              f"spread {o['delay_spread_s'] * 1e3:.2f}), step tau {o['step_tau_s'] * 1e3:5.1f} ms vs cell "
              f"{o['cell_step_tau_s'] * 1e3:5.1f} ({o['step_tau_rel_err']:+.1%}), held-out q RMSE / default "
              f"{o['track_q_ratio']:.3f}")
        print(f"{name:9s} delay {v['delay_fit_s'] * 1e3:6.2f} ms (hidden {v['delay_hidden_s'] * 1e3:5.1f}, "
              f"{v['delay_rel_err']:+.0%}; cell step dead {v['cell_step_dead_s'] * 1e3:5.1f}) | step tau fit "
              f"{v['fit_step_tau_s'] * 1e3:5.1f} ms vs cell {v['cell_step_tau_s'] * 1e3:5.1f} ({v['tau_rel_err']:+.0%}) | "
              f"held-out q RMSE fit/default {v['track_q_ratio']:.3f} | {v['terms']} | qdd_max {v['qdd_max_fit']:.2f} "
              f"(hidden {v['qdd_max_hidden']:.2f})")
        if "single_joint" in v:
            o = v["single_joint"]
            print(f"{'':9s} single-joint identification ({'kept' if o['kept'] else 'passed, refused' if o['passed'] else 'not passed'}): "
                  f"delay {o['delay_s'] * 1e3:6.2f} ms ({o['delay_rel_err']:+.0%}), step tau {o['step_tau_s'] * 1e3:5.1f} ms "
                  f"({o['step_tau_rel_err']:+.0%})")
        if "coupled" in v:
            o = v["coupled"]
            print(f"{'':9s} coupled: delay {o['delay_s'] * 1e3:6.2f} ms ({o['delay_rel_err']:+.1%}), step tau "
                  f"{o['step_tau_s'] * 1e3:5.1f} ms ({o['step_tau_rel_err']:+.1%}), held-out q RMSE all windows / default "
                  f"{o['track_q_ratio_all_windows']:.3f}")
    print(json.dumps(res["summary"]))
    if args.json:
        from ttjax.runs import write_json
        write_json(args.json, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
