"""`ttjax sysid-robot JOINTS.csv --out DIR`: identify the robot's servo from its joint logs (per joint time
constant, command-to-motion delay and its spread, speed and acceleration limits, a second-order term where
the held-out error earns it) and write servo_model.json (the rally env's `servo_model`), report.json and
residual PNGs."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HELP = "identify the robot's servo (delay, time constant, limits) from joint logs (CSV episode,t,cmd_*,q_*,qd_*)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ttjax.sysid_robot.windows import WINDOW_S

    parser.add_argument("data", help="joint log CSV: episode,t,cmd_<j>...,q_<j>...,qd_<j>... (s, m, rad, m/s, rad/s)")
    parser.add_argument("--out", required=True, help="output folder (written only when the fit succeeds)")
    parser.add_argument("--folds", type=int, default=4, help="cross-validation folds over episodes")
    parser.add_argument("--seed", type=int, default=0, help="seed of the fold assignment")
    parser.add_argument("--window-s", type=float, default=WINDOW_S,
                        help="open-loop window (s) over which the surrogate is simulated from the measured state")
    parser.add_argument("--coupled", action="store_true",
                        help="also fit the coupled model (the chain's mass matrix, the command slew) on the single-joint "
                             "windows (minutes on a CPU): servo_model.json is then the coupled model (format 2, which the rally env "
                             "steps through the MJCF's M(q)), the per-joint surrogate servo_model_per_joint.json")
    parser.add_argument("--servo-dt-s", type=float, default=0.0,
                        help="with --coupled: the logged qd is the position step over the robot's last servo step of "
                             "this length (s; 0: the instantaneous velocity)")


def run(args) -> int:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    out = Path(args.out)            # checked by the dispatcher (ttjax.cli.check_out) before any work
    from ttjax.sysid_robot.entry import identify_file

    progress = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    identify_file(args.data, out, folds=args.folds, seed=args.seed, window_s=args.window_s, progress=progress,
                  coupled=args.coupled, servo_dt_s=args.servo_dt_s)
    print(f"{out}/servo_model.json")
    return 0
