"""`ttjax sysid DATA.csv --out DIR`: fit the ball model to recorded trajectories, trace the residual
to missing effects, add them, and write report.json, residual PNGs and ball_model.json."""

from __future__ import annotations

import argparse
import sys

HELP = "fit the ball model to recorded trajectories (CSV traj_id,t,x,y,z), find missing effects, report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from ttjax.sysid.loop import LoopConfig

    d = LoopConfig()
    parser.add_argument("data", help="CSV with header traj_id,t,x,y,z (seconds, metres)")
    parser.add_argument("--out", required=True, help="output folder, written only when the fit succeeds; an "
                        "earlier sysid report there is replaced whole")
    parser.add_argument("--frame", choices=("world", "auto"), default="world",
                        help="data frame: 'world' (origin at the table centre, z up, robot at y < 0) or "
                             "'auto' (find the table plane from the bounces and the flight direction)")
    parser.add_argument("--transform", default=None, metavar="TX,TY,TZ,YAW_DEG",
                        help="rigid data->world transform applied before the fit: rotate by YAW_DEG about z, "
                             "then translate (m)")
    parser.add_argument("--folds", type=int, default=d.folds, help="cross-validation folds over trajectories")
    parser.add_argument("--search-trajectories", type=int, default=d.search_trajectories,
                        help="trajectories the effect search runs on (final numbers use all)")
    parser.add_argument("--max-rounds", type=int, default=d.max_rounds, help="most effects to add")
    parser.add_argument("--seed", type=int, default=d.seed,
                        help="seed of the fold assignment and of the search's trajectory subset")
    parser.add_argument("--fit-step-ms", default="auto",
                        help="integration step of the fit's ball model (ms), or 'auto': 8 ms where trajectories "
                             "x duration is at most 150 s, else 16 ms; a finer step costs time in proportion")
    parser.add_argument("--timestamps", choices=("strict", "repair"), default="repair",
                        help="times within a trajectory: 'strict' refuses any that do not increase; 'repair' "
                             "sorts a few out-of-order frames, drops exact duplicates (same t and position) "
                             "and handles rows at one time with different positions per --same-time; "
                             "report.json counts each")
    parser.add_argument("--same-time", choices=("drop", "average"), default="drop",
                        help="with --timestamps repair: rows at one time with different positions are all "
                             "dropped, or replaced by their mean")
    parser.add_argument("--fit-contacts", default="auto", choices=("auto", "1", "2"),
                        help="contacts the fit resolves inside one step: 'auto' takes 2 where the data show "
                             "impacts at the net (a net hit and the bounce after it in one step), else 1")


def _parse_transform(text: str):
    from ttjax.sysid.pipeline import parse_transform

    return parse_transform(text)


def check_out(args) -> None:
    """Before the fit: an existing --out folder must be empty or an earlier sysid report (replaced
    whole when this fit succeeds), never a folder of other files."""
    from ttjax.sysid.pipeline import check_out as check

    check(args.out)


def run(args) -> int:
    import os

    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from ttjax.sysid import use_cpu_cores

    if sys.argv[1:2] == ["sysid"]:
        # This process is `ttjax sysid` (not a caller's, e.g. a test run's): one XLA CPU device
        # per core. JAX is imported by now but its backend starts at the first array.
        use_cpu_cores()
    from ttjax.sysid.pipeline import identify

    identify(args.data, args.out, frame=args.frame, transform=args.transform, folds=args.folds,
             search_trajectories=args.search_trajectories, max_rounds=args.max_rounds, seed=args.seed,
             fit_step_ms=args.fit_step_ms, timestamps=args.timestamps, same_time=args.same_time,
             fit_contacts=args.fit_contacts)
    print(f"{args.out}/report.json")
    return 0
