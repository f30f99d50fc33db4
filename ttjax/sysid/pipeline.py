"""The whole `ttjax sysid` fit of one CSV as a function: read and check the detections, segment,
bring them into the world frame, prepare the problem, run the effect search and write the report
folder. `ttjax sysid` (ttjax.cli.sysid) and `ttjax isr2`'s identification step both call
`identify`; the messages are the CLI's (to `log`, stderr by default).
"""

from __future__ import annotations

import math
import os
import sys
import time
from pathlib import Path

import numpy as np

from ttjax.errors import InputError


def _stderr(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def parse_transform(text: str):
    """'TX,TY,TZ,YAW_DEG' -> (rotation (3, 3), offset (3,)): rotate by YAW_DEG about z, then translate."""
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


def check_out(out) -> None:
    """An existing out folder must be empty or an earlier sysid report (replaced whole when the fit
    succeeds), never a folder of other files."""
    out = Path(out)
    if out.is_dir() and any(out.iterdir()) and not (out / "report.json").is_file():
        raise InputError("holds files that are not a ttjax sysid report (which would be replaced); "
                         "name a new or empty folder", file=str(out), field="--out")


def _options(out_dir, frame: str, folds, search_trajectories, max_rounds, seed, fit_step_ms) -> tuple:
    """The search's options checked (LoopConfig's defaults where None), the out folder too, and the
    XLA cache set up: (folds, search_trajectories, max_rounds, seed, fit step in ms or None for auto)."""
    from ttjax.sysid import loop

    d = loop.LoopConfig()
    folds = d.folds if folds is None else int(folds)
    search_trajectories = d.search_trajectories if search_trajectories is None else int(search_trajectories)
    max_rounds = d.max_rounds if max_rounds is None else int(max_rounds)
    seed = d.seed if seed is None else int(seed)
    if frame not in ("world", "auto"):
        raise InputError(f"must be 'world' or 'auto', got {frame!r}", field="--frame")
    check_out(out_dir)
    loop.use_compilation_cache()
    step_ms = None
    if fit_step_ms != "auto":
        try:
            step_ms = float(fit_step_ms)
        except ValueError:
            raise InputError(f"must be a number of ms or 'auto', got {fit_step_ms!r}", field="--fit-step-ms") from None
        if not 1.0 <= step_ms <= 40.0:
            raise InputError(f"must be between 1 and 40 ms, got {step_ms:g}", field="--fit-step-ms")
    if folds < 2:
        raise InputError(f"must be >= 2, got {folds}", field="--folds")
    if search_trajectories < 2 * folds:
        raise InputError(f"must be >= 2 x folds ({2 * folds}), got {search_trajectories}",
                         field="--search-trajectories")
    return folds, search_trajectories, max_rounds, seed, step_ms


def _read(data: str, frame: str, transform, timestamps: str, same_time: str, max_trajectories, folds: int):
    """The detections read, repaired, cut at gaps, transformed, segmented and brought into the world
    frame (and checked there): (traj, seg, applied (the report's record of it), notes to log)."""
    from ttjax.sysid import frame as frame_mod
    from ttjax.sysid import io, segment

    traj, repairs = io.read_detections(data, timestamps=timestamps, same_time=same_time)
    notes = []   # logged once the data passed every check: a refused file gets its one error line only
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
    if max_trajectories is not None and traj.n_trajectories > int(max_trajectories):
        traj = traj.subset(np.arange(int(max_trajectories)))
    if traj.n_trajectories < folds:
        raise InputError(f"{traj.n_trajectories} trajectories, need at least --folds = {folds}", file=data)
    applied = {"frame": frame, "timestamps": repairs, "time_gaps": gaps}
    if max_trajectories is not None:
        applied["max_trajectories"] = int(max_trajectories)
    if transform is not None:
        rot, off = transform
        traj = traj.transformed(rot, off)
        applied["transform"] = {"rotation": np.asarray(rot).tolist(), "offset_m": np.asarray(off).tolist()}
    seg = segment.segment(traj)
    if frame == "auto":
        traj, seg, info = frame_mod.to_world(traj, seg)
        applied["auto_frame"] = info
    frame_mod.check_world(traj, seg, data)
    return traj, seg, applied, notes


def _cut_unmodelled(traj, seg, applied: dict, log):
    """Impacts with no surface in the model (a racket, the launcher's mouth, the table's edge):
    each flight between them is fitted as a trajectory of its own; the tosses among them are
    recognised (segment.tosses: no spin is read on one). Returns (traj, seg, toss (N,) bool)."""
    from ttjax.sysid import segment

    traj, seg, cuts = segment.split_at_unmodelled(traj, seg)
    toss = cuts.pop("toss")
    cuts["toss_ids"] = [traj.traj_id[i] for i in np.flatnonzero(toss)]
    applied["unmodelled_impacts"] = cuts
    imp = cuts["impacts"]
    log(f"[sysid] {imp['found']} impacts: {imp['table_bounces']} table bounces, {imp['net_hits']} net hits, "
        f"{imp['floor_hits']} floor hits, {imp['no_surface']} with no surface in the model (at most "
        f"{imp['most_in_one_trajectory']} in one trajectory)")
    if cuts["unmodelled_impacts"]:
        log(f"[sysid] {cuts['unmodelled_impacts']} impacts the model has no surface for (in "
            f"{cuts['trajectories_cut']} trajectories): cut there, {cuts['pieces']} flights kept, "
            f"{cuts['pieces_dropped']} short ones ({cuts['points_dropped']} points) dropped")
    if cuts["pieces_not_in_free_flight"]:
        log(f"[sysid] {cuts['pieces_not_in_free_flight']} flights not in free flight (slow and falling at under a "
            f"third of gravity: a ball held or rolling; {cuts['points_not_in_free_flight']} points) dropped")
    if cuts["tosses"]:
        log(f"[sysid] {cuts['tosses']} tosses (one slow rising flight: a serve's toss), their spin held at 0")
    return traj, seg, toss


def _xla_record(applied: dict) -> None:
    """The XLA devices, whether XLA's CPU code was pinned (ttjax.sysid.use_cpu_cores) and what numpy's
    kernels are (ttjax.sysid.host_numerics, pinned by ttjax.sysid.pin_host_numerics): with both pinned,
    the figures are meant to be the same bits on any x86-64 host with AVX2, whatever its cores."""
    import jax

    from ttjax.sysid import PINNED_CPU_FLAGS, host_numerics

    applied["xla_devices"] = len(jax.local_devices(backend="cpu"))   # the fit's (fit.Fitter)
    applied["xla_cpu_code_pinned"] = all(f in os.environ.get("XLA_FLAGS", "").split() for f in PINNED_CPU_FLAGS)
    applied["host_numerics"] = host_numerics()


def identify(data, out_dir, *, frame: str = "world", transform=None, folds: int | None = None,
             search_trajectories: int | None = None, max_rounds: int | None = None, seed: int | None = None,
             fit_step_ms: str | float = "auto", timestamps: str = "repair", same_time: str = "drop",
             fit_contacts: str | int = "auto", max_trajectories: int | None = None, log=_stderr) -> dict:
    """Fit the ball model to the detections CSV `data` (traj_id,t,x,y,z) and write report.json, the
    PNGs, fit.npz and ball_model.json into `out_dir` (whole, only when the fit succeeds); returns the
    report. `transform`: None, 'TX,TY,TZ,YAW_DEG' or (rotation, offset). `max_trajectories`: keep the
    first that many trajectories (in file order) after the timestamp checks. Defaults are
    ttjax.sysid.loop.LoopConfig's. A bad file or option is one InputError, nothing written."""
    from ttjax.sysid import loop, report

    folds, search_trajectories, max_rounds, seed, step_ms = _options(
        out_dir, frame, folds, search_trajectories, max_rounds, seed, fit_step_ms)
    if isinstance(transform, str):
        transform = parse_transform(transform)
    data = str(data)
    t0 = time.perf_counter()
    traj, seg, applied, notes = _read(data, frame, transform, timestamps, same_time, max_trajectories, folds)
    for note in notes:
        log(note)
    traj, seg, toss = _cut_unmodelled(traj, seg, applied, log)
    _xla_record(applied)
    log(f"[sysid] {traj.n_trajectories} trajectories, {traj.n_points} points; {seg.outliers_rejected} false "
        f"detections rejected; noise floor {seg.noise_floor_m * 1e3:.2f} mm "
        f"(per axis {np.round(seg.noise_sigma_m * 1e3, 2).tolist()} mm)")
    fit_dt_s = loop.auto_fit_step(traj) if fit_step_ms == "auto" else step_ms / 1000
    config = loop.LoopConfig(folds=folds, search_trajectories=search_trajectories, fit_dt_s=fit_dt_s,
                             max_rounds=max_rounds, seed=seed,
                             fit_contacts_per_step=None if fit_contacts == "auto" else int(fit_contacts))
    problem = loop.prepare(traj, seg, config, tosses=toss)
    log(f"[sysid] fit step {problem.spec.dt_s * 1e3:g} ms, {problem.spec.model.max_impacts_per_step} contact(s) "
        f"per step")
    result = loop.search(problem, config, log=log)
    elapsed = time.perf_counter() - t0
    applied["wall_time_s"] = elapsed
    applied["cpu_time_s"] = time.process_time()
    out = report.write(out_dir, problem, result, config, applied)
    b, f = out["baseline"], out["final"]
    log(f"[sysid] baseline held-out {b['holdout_rmse_m'] * 1e3:.2f} mm forecast {b['forecast_rmse_m'] * 1e3:.2f} mm"
        f" -> final {f['terms']['effects']} held-out {f['holdout_rmse_m'] * 1e3:.2f} mm forecast "
        f"{f['forecast_rmse_m'] * 1e3:.2f} mm; noise floor {out['noise_floor_m'] * 1e3:.2f} mm; "
        f"unexplained: {out['unexplained']}; {elapsed:.0f} s")
    return out
