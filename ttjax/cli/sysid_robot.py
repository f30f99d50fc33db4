"""`ttjax sysid-robot JOINTS.csv --out DIR`: identify the robot's servo from its joint logs (per joint time
constant, command-to-motion delay and its spread, speed and acceleration limits, a second-order term where
the held-out error earns it) and write servo_model.json (the rally env's `servo_model`), report.json and
residual PNGs."""

from __future__ import annotations

import argparse
import datetime
import os
import sys
import time
from pathlib import Path

from ttjax.errors import InputError

HELP = "identify the robot's servo (delay, time constant, limits) from joint logs (CSV episode,t,cmd_*,q_*,qd_*)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ttjax.sysid_robot.windows import WINDOW_S

    parser.add_argument("data", help="joint log CSV: episode,t,cmd_<j>...,q_<j>...,qd_<j>... (s, m, rad, m/s, rad/s)")
    parser.add_argument("--out", required=True, help="output folder (written only when the fit succeeds)")
    parser.add_argument("--folds", type=int, default=4, help="cross-validation folds over episodes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fold assignment")
    parser.add_argument("--window-s", type=float, default=WINDOW_S,
                        help="open-loop window (s) over which the surrogate is simulated from the measured state")


def run(args) -> int:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    out = Path(args.out)            # checked by the dispatcher (ttjax.cli.check_out) before any work
    if args.folds < 2:
        raise InputError(f"must be >= 2, got {args.folds}", field="--folds")
    if not 0.02 <= args.window_s <= 2.0:
        raise InputError(f"must be between 0.02 and 2 s, got {args.window_s:g}", field="--window-s")
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.sysid_robot import identify, report

    t0 = time.perf_counter()
    log = read_joint_log(args.data)
    progress = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    ident = identify.identify(log, folds=args.folds, seed=args.seed, window_s=args.window_s, progress=progress)
    made = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    rep = report.write(out, ident, {"folds": args.folds, "seed": args.seed, "window_s": args.window_s, "made": made,
                                    "cpu_time_s": time.process_time()})
    s = rep["summary"]
    progress(f"[sysid-robot] terms {s['terms']}; held-out q RMSE fit / default: median "
             f"{s['final_over_default_q_median']:.3f}, worst joint {s['final_over_default_q_max']:.3f}; "
             f"{time.perf_counter() - t0:.0f} s")
    print(f"{out}/servo_model.json")
    return 0
