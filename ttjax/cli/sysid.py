"""`ttjax sysid DATA.csv --out DIR`: fit the ball model to recorded trajectories, trace the residual
to missing effects, add them, and write report.json, residual PNGs and ball_model.json."""

from __future__ import annotations

import argparse
import math
import sys
import time

import numpy as np

from ttjax.errors import InputError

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
    try:
        vals = [float(v) for v in text.split(",")]
    except ValueError:
        raise InputError(f"must be four numbers TX,TY,TZ,YAW_DEG, got {text!r}", field="--transform") from None
    if len(vals) != 4 or not all(math.isfinite(v) for v in vals):
        raise InputError(f"must be four finite numbers TX,TY,TZ,YAW_DEG, got {text!r}", field="--transform")
    tx, ty, tz, yaw = vals
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return rot, np.array([tx, ty, tz])


def check_out(args) -> None:
    """Before the fit: an existing --out folder must be empty or an earlier sysid report (replaced
    whole when this fit succeeds), never a folder of other files."""
    from pathlib import Path

    out = Path(args.out)
    if out.is_dir() and any(out.iterdir()) and not (out / "report.json").is_file():
        raise InputError("holds files that are not a ttjax sysid report (which would be replaced); "
                         "name a new or empty folder", file=str(out), field="--out")


def run(args) -> int:
    import os

    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from ttjax.sysid import use_cpu_cores

    if sys.argv[1:2] == ["sysid"]:
        # This process is `ttjax sysid` (not a caller's, e.g. a test run's): one XLA CPU device
        # per core. JAX is imported by now but its backend starts at the first array.
        use_cpu_cores()
    from ttjax.sysid import frame, io, loop, report, segment

    loop.use_compilation_cache()

    if args.fit_step_ms != "auto":
        try:
            step_ms = float(args.fit_step_ms)
        except ValueError:
            raise InputError(f"must be a number of ms or 'auto', got {args.fit_step_ms!r}", field="--fit-step-ms") from None
        if not 1.0 <= step_ms <= 40.0:
            raise InputError(f"must be between 1 and 40 ms, got {step_ms:g}", field="--fit-step-ms")
    if args.folds < 2:
        raise InputError(f"must be >= 2, got {args.folds}", field="--folds")
    if args.search_trajectories < 2 * args.folds:
        raise InputError(f"must be >= 2 x folds ({2 * args.folds}), got {args.search_trajectories}",
                         field="--search-trajectories")
    transform = _parse_transform(args.transform) if args.transform else None
    t0 = time.perf_counter()
    traj, repairs = io.read_detections(args.data, timestamps=args.timestamps, same_time=args.same_time)
    notes = []   # printed once the data passed every check: a refused file gets its one error line only
    if repairs["trajectories_repaired"]:
        notes.append(f"[sysid] timestamps repaired in {repairs['trajectories_repaired']} trajectories: "
                     f"{repairs['frames_reordered']} out-of-order frames sorted in, "
                     f"{repairs['exact_duplicates_dropped']} exact duplicates dropped, {repairs['same_time_groups']} "
                     f"times with differing positions ({repairs['same_time_rows_dropped']} rows dropped, "
                     f"{repairs['same_time_rows_averaged']} averaged)")
    traj, gaps = io.split_at_gaps(traj)
    if gaps["gaps"]:
        notes.append(f"[sysid] {gaps['gaps']} gaps of more than {io.FLIGHT_GAP_S:g} s without a detection (in "
                     f"{gaps['trajectories_cut']} trajectories): cut there, {gaps['pieces']} trajectories kept, "
                     f"{gaps['pieces_dropped']} short parts ({gaps['points_dropped']} points) dropped")
    if traj.n_trajectories < args.folds:
        raise InputError(f"{traj.n_trajectories} trajectories, need at least --folds = {args.folds}", file=args.data)
    applied = {"frame": args.frame, "timestamps": repairs, "time_gaps": gaps}
    if transform is not None:
        rot, off = transform
        traj = traj.transformed(rot, off)
        applied["transform"] = {"rotation": rot.tolist(), "offset_m": off.tolist()}
    seg = segment.segment(traj)
    if args.frame == "auto":
        traj, seg, info = frame.to_world(traj, seg)
        applied["auto_frame"] = info
    frame.check_world(traj, seg, args.data)
    for note in notes:
        print(note, file=sys.stderr)
    # Impacts with no surface in the model (a paddle, the launcher's mouth, the table's edge):
    # each flight between them is fitted as a trajectory of its own.
    traj, seg, applied["unmodelled_impacts"] = segment.split_at_unmodelled(traj, seg)
    cuts = applied["unmodelled_impacts"]
    if cuts["unmodelled_impacts"]:
        print(f"[sysid] {cuts['unmodelled_impacts']} impacts the model has no surface for (in "
              f"{cuts['trajectories_cut']} trajectories): cut there, {cuts['pieces']} flights kept, "
              f"{cuts['pieces_dropped']} short ones ({cuts['points_dropped']} points) dropped", file=sys.stderr)
    if cuts["pieces_not_in_free_flight"]:
        print(f"[sysid] {cuts['pieces_not_in_free_flight']} flights not in free flight (slow and falling at under a "
              f"third of gravity: a ball held or rolling; {cuts['points_not_in_free_flight']} points) dropped",
              file=sys.stderr)
    import jax

    applied["xla_devices"] = len(jax.local_devices())
    print(f"[sysid] {traj.n_trajectories} trajectories, {traj.n_points} points; {seg.outliers_rejected} false "
          f"detections rejected; noise floor {seg.noise_floor_m * 1e3:.2f} mm "
          f"(per axis {np.round(seg.noise_sigma_m * 1e3, 2).tolist()} mm)", file=sys.stderr)
    fit_dt_s = loop.auto_fit_step(traj) if args.fit_step_ms == "auto" else step_ms / 1000
    config = loop.LoopConfig(folds=args.folds, search_trajectories=args.search_trajectories, fit_dt_s=fit_dt_s,
                             max_rounds=args.max_rounds, seed=args.seed,
                             fit_contacts_per_step=None if args.fit_contacts == "auto" else int(args.fit_contacts))
    problem = loop.prepare(traj, seg, config)
    print(f"[sysid] fit step {problem.spec.dt_s * 1e3:g} ms, {problem.spec.model.max_impacts_per_step} contact(s) "
          f"per step", file=sys.stderr)
    result = loop.search(problem, config, log=lambda m: print(m, file=sys.stderr, flush=True))
    elapsed = time.perf_counter() - t0
    applied["wall_time_s"] = elapsed
    applied["cpu_time_s"] = time.process_time()
    out = report.write(args.out, problem, result, config, applied)
    b, f = out["baseline"], out["final"]
    print(f"[sysid] baseline held-out {b['holdout_rmse_m'] * 1e3:.2f} mm forecast {b['forecast_rmse_m'] * 1e3:.2f} mm"
          f" -> final {f['terms']['effects']} held-out {f['holdout_rmse_m'] * 1e3:.2f} mm forecast "
          f"{f['forecast_rmse_m'] * 1e3:.2f} mm; noise floor {out['noise_floor_m'] * 1e3:.2f} mm; "
          f"unexplained: {out['unexplained']}; {elapsed:.0f} s", file=sys.stderr)
    print(f"{args.out}/report.json")
    return 0
