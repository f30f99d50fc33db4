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
