"""The final effect set A fitted on all 88 MPI throws; residuals, predicted positions and fitted
states to runs/diag/final.pkl for the residual diagnostics (seam.py, sensing.py)."""
import os, sys, time, pickle
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, mpi_problem
from ttjax.sysid import loop

t0 = time.time()
traj, seg, cfg, pb = mpi_problem()
idx = np.arange(traj.n_trajectories)
base = loop.evaluate(pb, [()], idx, cfg, cross_validate=False)[0]
ev0 = loop.evaluate(pb, [A], idx, cfg, warm=[(base.shared, base.local)], cross_validate=False)[0]
local = loop._own_quantities(pb, cfg, ev0, base.local, idx, log=print)
evA = loop.evaluate(pb, [A], idx, cfg, warm=[(ev0.shared, local)], cross_validate=False)[0]
print("A in-sample %.2f mm, %.0f s" % (evA.rmse * 1e3, time.time() - t0))
r = pb.fitter.residuals(evA.shared, evA.local, pb.data)
pickle.dump({"res": r, "shared": evA.shared, "local": evA.local, "t": traj.t_s, "pos": traj.pos_m,
             "inlier": seg.inlier, "valid": traj.valid, "impact_t": seg.impact_t_s, "impact_table": seg.impact_is_table,
             "floor": seg.noise_floor_m, "sigma": seg.noise_sigma_m, "early": pb.early, "late": pb.late},
            open("runs/diag/final.pkl", "wb"))
print("done", time.time() - t0)
