import os, sys, time, pickle
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, mpi_problem
from ttjax.sysid import loop, effects as E
t0=time.time()
traj, seg, cfg, pb = mpi_problem()
d = pickle.load(open("runs/diag/fitsets.pkl","rb"))
shA, locA = d["shared"]["A"], d["local"]["A"]
n = traj.n_trajectories
extras = [("drag_coefficient",), ("wind",), ("clock_rate",), ("drag_coefficient","wind","clock_rate","magnus_strength","spin_decay","gravity","linear_drag", "table_tilt","table_height")]
rows = np.tile(np.arange(n), len(extras))
group = np.arange(len(rows))
fs = np.stack([E.free_masks(A + extras[k])[0] for k in range(len(extras)) for _ in range(n)])
fl = np.stack([E.free_masks(A + extras[k])[1] for k in range(len(extras)) for _ in range(n)])
data = {k: v[rows] for k, v in pb.data.items()}
res = pb.fitter.fit(np.broadcast_to(shA, (len(rows), E.N_SHARED)), locA[rows], data, fs, fl, np.ones(len(rows)), pb.inlier[rows],
                    seg.noise_floor_m, group=group, lo=pb.lo, hi=pb.hi, local_lo=pb.local_lo, local_hi=pb.local_hi, max_iterations=40, uncertainties=False)
r = pb.fitter.residuals(res.shared, res.local, data)
dist2 = np.sum(r**2, -1); m = pb.inlier[rows] > 0
per = np.sqrt(np.where(m, dist2, 0).sum(1) / m.sum(1))
rA = pb.fitter.residuals(shA, locA, pb.data); perA = np.sqrt(np.where(pb.inlier>0, np.sum(rA**2,-1), 0).sum(1)/pb.inlier.sum(1))
import csv
rec = np.array([mm["recording"] for mm in csv.DictReader(open("data/real/mpi_launcher_meta.csv"))])
print("A per-traj pooled %.2f mm" % (np.sqrt(np.mean(perA**2))*1e3))
for k, e in enumerate(extras):
    p = per[k*n:(k+1)*n]
    print(e, "pooled %.2f mm" % (np.sqrt(np.mean(p**2))*1e3), {g: round(float(np.median(p[rec==g]))*1e3, 2) for g in np.unique(rec)})
    sh = res.shared[k*n:(k+1)*n]
    for name in ("drag_kd_per_m", "wind_mps", "clock_rate_error", "gravity_mps2", "sensor_tilt_rad", "linear_drag_per_s", "magnus_km"):
        if E.free_masks(A+e)[0][E.SHARED_INDEX[name]].any():
            v = sh[:, E.SHARED_INDEX[name]]
            print("   ", name, {g: np.round(np.median(v[rec==g],0),4).tolist() for g in np.unique(rec)})
pickle.dump({"res": r, "shared": res.shared, "local": res.local, "extras": extras, "per": per}, open("runs/diag/pertraj.pkl", "wb"))
print("done", time.time()-t0)
