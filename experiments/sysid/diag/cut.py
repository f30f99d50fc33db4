import os, sys, time, pickle, csv
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, META, mpi_problem
from ttjax.sysid import loop, effects as E
traj, seg, cfg, pb = mpi_problem()
d = pickle.load(open("runs/diag/fitsets.pkl","rb"))
rec = np.array([m["recording"] for m in csv.DictReader(open(META))])
shA, locA = d["shared"]["A"], d["local"]["A"]
fs, fl = E.free_masks(A)
n = traj.n_trajectories
cuts = [0.05, 0.1, 0.2]
rows = np.tile(np.arange(n), len(cuts))
w = np.concatenate([pb.inlier * (traj.t_s >= c) for c in cuts])
data = {k: v[rows] for k, v in pb.data.items()}
res = pb.fitter.fit(shA, locA[rows], data, np.zeros(E.N_SHARED, bool), fl, np.zeros(len(rows)), w, seg.noise_floor_m,
                    local_lo=pb.local_lo, local_hi=pb.local_hi, max_iterations=40, uncertainties=False)
r = pb.fitter.residuals(shA, res.local, data)
d2 = np.sum(r**2, -1)
for k, c in enumerate(cuts):
    sl = slice(k*n, (k+1)*n); m = w[sl] > 0
    per = np.sqrt(np.where(m, d2[sl], 0).sum(1) / m.sum(1))
    print("points t >= %.2f s: pooled %.2f mm" % (c, np.sqrt(np.where(m, d2[sl], 0).sum() / m.sum())*1e3),
          {g: round(float(np.median(per[rec == g]))*1e3, 2) for g in np.unique(rec)})
