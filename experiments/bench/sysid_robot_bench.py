"""The robot identification's measured results on a CPU (experiments/bench/RESULTS.md quotes them):

    python experiments/bench/sysid_robot_bench.py [--cell-logs DIR [--cell-coupled [--cell-servo-dt-s H]]]
        [--out experiments/bench/sysid_robot_cpu.json]

1. control: logs of the default surrogate itself (servo_step from fit_servo's safe command sequences,
   16 smooth random + 8 step sequences of 2.4 s, and 8 more per fraction in --extra-steps) -> its
   parameters back, no term;
2. injected delay on the surrogate (per-joint delays, not multiples of the tick) -> recovered;
3. dynamics mode (the MJCF's step in plain MuJoCo, as fit_servo; mjx.step gives the same logs, see the
   long-tier test) with and without an injected delay -> the fitted delays' difference against the
   injected, and the absolute fit (which also holds the MJCF's own second-order lag);
4. with --cell-logs (experiments/bench/sysid_robot_logs.py's output): the fit on the cell's log and the
   issue's bars (experiments/bench/sysid_robot_bars.py); --cell-coupled: that fit with --coupled (the coupled
   fit's bars too).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import jax.numpy as jnp
import numpy as np

INJECTED_S = (0.012, 0.008, 0.015, 0.010, 0.020, 0.007, 0.013, 0.018)
SURROGATE_DELAYS_S = (0.004, 0.006, 0.011, 0.012, 0.0095, 0.013, 0.0137, 0.009)
EXTRA_STEPS = "0.1,0.2,0.3"   # the cell logs' too (sysid_robot_logs.py --extra-steps)


def _fit(log):
    from ttjax.sysid_robot import identify

    t0 = time.perf_counter()
    ident = identify.identify(log, progress=lambda m: None)
    return ident, time.perf_counter() - t0


def _summary(ident, truth_delay, truth_tau=None) -> dict:
    from ttjax.sysid_robot import report

    p = ident.params
    rep = report.build(ident, {})
    d = np.asarray(p.delay_s)
    out = {"terms": {n: rep["per_joint"][n]["terms"] for n in rep["per_joint"]},
           "delay_fit_ms": np.round(d * 1e3, 3).tolist(), "tau_fit_ms": np.round(np.asarray(p.tau_s) * 1e3, 3).tolist(),
           "spread_ms": np.round(np.asarray(p.delay_spread_s) * 1e3, 3).tolist(),
           "holdout_q_ratio_fit_over_default": [round(rep["per_joint"][n]["final_over_default"]["q"], 4)
                                                for n in rep["per_joint"]],
           "single_joint_tested": ident.single["tested"].astype(int).tolist(),
           "single_joint_z": np.round(ident.single["z"], 2).tolist(),
           "wall_s": round(ident.wall_time_s, 1)}
    if truth_delay is not None:
        t = np.asarray(truth_delay)
        out["delay_abs_err_ms_max"] = float(np.max(np.abs(d - t)) * 1e3)
        out["delay_rel_err_max"] = float(np.max(np.abs(d - t) / np.where(t > 0, t, np.inf))) if np.any(t > 0) else None
    if truth_tau is not None:
        out["tau_rel_err_max"] = float(np.max(np.abs(np.asarray(p.tau_s) / np.asarray(truth_tau) - 1)))
    return out


def main(argv=None) -> int:
    from ttjax import robot
    from ttjax.robot.servo import load_servo_params
    from ttjax.runs import write_json
    from ttjax.sysid_robot import record

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cell-logs", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=Path(__file__).with_name("sysid_robot_cpu.json"))
    ap.add_argument("--extra-steps", default=EXTRA_STEPS, metavar="F1,F2,...",
                    help="more single-joint step sequences per joint at these fractions of the speed limit")
    ap.add_argument("--cell-coupled", action="store_true", help="the cell's fit with --coupled")
    ap.add_argument("--cell-servo-dt-s", type=float, default=0.0, help="and its --servo-dt-s")
    args = ap.parse_args(argv)
    lim, q0, default = robot.default_limits(), robot.home_q(), load_servo_params()
    extra = tuple(float(v) for v in args.extra_steps.split(",") if v)
    cmds = record.commands(lim, q0, 0, 16, 2.4, extra_step_fractions=extra)
    res = {"device": "shared 2-core CPU VM",
           "logs": f"16 smooth random + {8 * (1 + len(extra))} single-joint step sequences (60 % and {list(extra)} of "
                   "the speed limit) of 2.4 s at a 4 ms tick, safe"}
    ident, _ = _fit(record.surrogate_log(default, lim, cmds, q0))
    res["control"] = _summary(ident, np.zeros(8), np.asarray(default.tau_s))
    print("control", res["control"])
    truth = default.replace(delay_s=jnp.asarray(SURROGATE_DELAYS_S, jnp.float32))
    ident, _ = _fit(record.surrogate_log(truth, lim, cmds, q0))
    res["surrogate_injected"] = _summary(ident, SURROGATE_DELAYS_S, np.asarray(default.tau_s))
    print("surrogate_injected", res["surrogate_injected"])
    dyn = {}
    for name, d in (("zero", 0.0), ("injected", np.asarray(INJECTED_S, np.float32))):
        t0 = time.perf_counter()
        log = record.dynamics_log(cmds, q0, delay_s=d, n_substeps=3, backend="mujoco")
        rec_s = time.perf_counter() - t0
        ident, _ = _fit(log)
        dyn[name] = _summary(ident, np.zeros(8) + d)
        dyn[name]["record_s"] = round(rec_s, 1)
        dyn[name]["first_order_delay_ms"] = np.round(ident.base.theta[:, 1] * 1e3, 3).tolist()
        sj = ident.single
        dyn[name]["single_joint"] = {"taken": sj["taken"].astype(int).tolist(), "z": np.round(sj["z"], 1).tolist(),
                                     "second_order_delay_ms": None if sj["second_order"] is None else
                                     np.round(sj["second_order"][:, 1] * 1e3, 3).tolist(),
                                     "second_order_wn": None if sj["second_order"] is None else
                                     np.round(sj["second_order"][:, 2], 2).tolist()}
    # Like with like: the first-order-with-delay fits (the selection may take a second-order term at zero
    # injection, where the delay sits at its bound 0, and not with the injected delay).
    diff = np.asarray(dyn["injected"]["first_order_delay_ms"]) - np.asarray(dyn["zero"]["first_order_delay_ms"])
    dyn["injected_minus_zero_ms"] = np.round(diff, 3).tolist()
    dyn["injected_ms"] = (np.asarray(INJECTED_S) * 1e3).tolist()
    dyn["difference_rel_err_max"] = float(np.max(np.abs(diff / (np.asarray(INJECTED_S) * 1e3) - 1)))
    res["dynamics_mode"] = dyn
    print("dynamics_mode", dyn)
    if args.cell_logs:
        import sys
        import tempfile

        sys.path.insert(0, str(Path(__file__).parent))
        from sysid_robot_bars import bars

        from ttjax.cli import main as cli_main

        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            cli_args = ["--coupled", "--servo-dt-s", repr(args.cell_servo_dt_s)] if args.cell_coupled else []
            assert cli_main(["sysid-robot", str(args.cell_logs / "joints.csv"), "--out", f"{tmp}/fit", *cli_args]) == 0
            res["cell"] = {"cli_wall_s": round(time.perf_counter() - t0, 1), "cli_args": cli_args,
                           **bars(args.cell_logs, Path(tmp) / "fit")}
        print("cell", res["cell"]["summary"])
    write_json(args.out, res)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
