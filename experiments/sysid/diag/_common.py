"""The MPI launcher problem the diagnostic scripts share (run them from the repo root)."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")

from ttjax.sysid import frame, io, loop, segment  # noqa: E402

DATA = "../shared/data/real/mpi_launcher.csv"
META = "../shared/data/real/mpi_launcher_meta.csv"
ACCEPTED = ("table_friction", "table_restitution", "magnus_spin")  # what the loop accepts on it


def mpi_problem():
    """(trajectories, segmentation, LoopConfig, prepared Problem) of the MPI data in the world frame."""
    loop.use_compilation_cache()
    traj = io.load_csv(DATA)
    seg = segment.segment(traj)
    traj, seg, _ = frame.to_world(traj, seg)
    cfg = loop.LoopConfig()
    return traj, seg, cfg, loop.prepare(traj, seg, cfg)


def final_problem():
    """What the scripts reading the final fit share: (final fit dict of runs/diag/final.pkl,
    trajectories, segmentation, LoopConfig, Problem, recording name per throw, throw count)."""
    import csv
    import pickle

    import numpy as np

    with open("runs/diag/final.pkl", "rb") as f:
        final = pickle.load(f)
    traj, seg, cfg, pb = mpi_problem()
    with open(META) as f:
        rec = np.array([m["recording"] for m in csv.DictReader(f)])
    return final, traj, seg, cfg, pb, rec, traj.n_trajectories
