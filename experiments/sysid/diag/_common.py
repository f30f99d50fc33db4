"""The MPI launcher problem the diagnostic scripts share (run them from the repo root)."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

from ttjax.sysid import frame, io, loop, segment  # noqa: E402

DATA = "data/real/mpi_launcher.csv"
META = "data/real/mpi_launcher_meta.csv"
ACCEPTED = ("table_friction", "table_restitution", "magnus_spin")  # what the loop accepts on it


def _world():
    """(trajectories, segmentation) of the MPI data in the world frame (`--frame auto`)."""
    loop.use_compilation_cache()
    traj = io.load_csv(DATA)
    traj, seg, _ = frame.to_world(traj, segment.segment(traj))
    return traj, seg


def recordings(traj):
    """The launcher recording of each trajectory (mpi_launcher_meta.csv; split flights are "<id>/<k>")."""
    import csv

    import numpy as np

    with open(META) as f:
        rec_of = {m["traj_id"]: m["recording"] for m in csv.DictReader(f)}
    return np.array([rec_of[t.split("/")[0]] for t in traj.traj_id])


def mpi_problem():
    """(trajectories, segmentation, LoopConfig, prepared Problem) of the MPI data in the world frame."""
    traj, seg = _world()
    cfg = loop.LoopConfig()
    return traj, seg, cfg, loop.prepare(traj, seg, cfg)


def mpi_flights():
    """The MPI throws as `ttjax sysid --frame auto` prepares them (world frame, cut at unmodelled
    impacts): (trajectories, segmentation, recording name per flight, LoopConfig, Problem)."""
    traj, seg, _ = segment.split_at_unmodelled(*_world())
    cfg = loop.LoopConfig()
    return traj, seg, recordings(traj), cfg, loop.prepare(traj, seg, cfg)


def from_fit_npz(path):
    """The MPI flights as the CLI run that wrote `path` (its fit.npz) prepared them, and that run's final fit:
    (fit.npz arrays, trajectories, segmentation, recording per flight, LoopConfig with its automatic fit
    step, Problem, the final effects, the final per-flight quantities padded to the library's local slots)."""
    import dataclasses

    import numpy as np

    from ttjax.sysid import effects as E

    z = np.load(path)
    traj, seg, rec, cfg, _ = mpi_flights()
    cfg = dataclasses.replace(cfg, fit_dt_s=loop.auto_fit_step(traj))
    pb = loop.prepare(traj, seg, cfg)
    local = np.zeros((traj.n_trajectories, E.N_LOCAL), np.float32)
    local[:, :z["final_local"].shape[1]] = z["final_local"]
    return z, traj, seg, rec, cfg, pb, tuple(str(e) for e in z["final_effects"]), local


def final_problem():
    """What the scripts reading the final fit share: (final fit dict of runs/diag/final.pkl,
    trajectories, segmentation, LoopConfig, Problem, recording name per throw, throw count)."""
    import pickle

    with open("runs/diag/final.pkl", "rb") as f:
        final = pickle.load(f)
    traj, seg, cfg, pb = mpi_problem()
    return final, traj, seg, cfg, pb, recordings(traj), traj.n_trajectories


def compare(sets, evs, floor, rec, base_name, params):
    """Print each evaluated set against the first as a search round compares them (loop._compare: the
    held-out and forecast errors), its `params` (name -> shared slot) and its median per-throw
    RMSE by recording."""
    import numpy as np

    from ttjax.sysid import effects as E, loop

    n0 = len(sets[0])
    for s, ev in zip(sets, evs):
        z, gain, zf, gf = loop._compare(evs[0], ev, floor)
        per = np.sqrt(ev.insample_sse / ev.count)
        values = " ".join(f"{k} {ev.shared[E.SHARED_INDEX[slot]][0]:.4g}" for k, slot in params.items())
        print(f"{'+'.join(s[n0:]) or base_name:<44} in-sample {ev.rmse*1e3:.2f} held-out {ev.holdout_rmse*1e3:.2f} "
              f"forecast {ev.forecast_rmse*1e3:.2f} mm | vs {base_name}: gain {gain:+.3f} z {z:.1f}, forecast gain "
              f"{gf:+.3f} z {zf:.1f}, dBIC {ev.bic - evs[0].bic:.0f} | {values}")
        print("    median per-throw RMSE by recording: " + ", ".join(
            f"{g} {np.median(per[rec == g])*1e3:.2f}" for g in np.unique(rec)))
