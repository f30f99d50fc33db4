"""Is the MPI residual a flight-model error or a bounce-model error? Each throw's own quantities
(initial state and spin) refitted under the final shared values (A) on the points before its first
bounce only, and on the points after it only; if each part alone fits to the floor but not both
together, the bounce is what the model gets wrong. Reads runs/diag/final.pkl."""
import os, pickle, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, final_problem
from ttjax.sysid import effects as E

t0 = time.time()
d, traj, seg, cfg, pb, rec, n = final_problem()
fs, fl = E.free_masks(A)
parts = {"all points": pb.inlier, "before the first bounce": pb.early,
         "after it": (pb.late & pb.inlier.astype(bool)).astype(np.float32)}
rows = np.tile(np.arange(n), len(parts))
w = np.concatenate(list(parts.values()))
data = {k: v[rows] for k, v in pb.data.items()}
res = pb.fitter.fit(d["shared"], d["local"][rows], data, np.zeros(E.N_SHARED, bool), fl, np.zeros(len(rows)), w,
                    seg.noise_floor_m, local_lo=pb.local_lo, local_hi=pb.local_hi, max_iterations=40,
                    uncertainties=False)
r = pb.fitter.residuals(d["shared"], res.local, data)
d2 = np.sum(r.astype(np.float64) ** 2, -1)
groups = np.unique(rec)
print(f"noise floor {seg.noise_floor_m * 1e3:.2f} mm; RMSE (mm) of the points each fit saw, pooled and median per throw by recording")
print(f"{'fitted on':<26} pooled  " + "  ".join(f"{g[:18]:>18}" for g in groups))
for k, (name, wk) in enumerate(parts.items()):
    sl = slice(k * n, (k + 1) * n)
    mk = wk > 0
    per = np.sqrt(np.where(mk, d2[sl], 0).sum(1) / np.maximum(mk.sum(1), 1))
    pooled = np.sqrt(np.where(mk, d2[sl], 0).sum() / mk.sum())
    print(f"{name:<26} {pooled * 1e3:6.2f}  " + "  ".join(f"{np.median(per[rec == g]) * 1e3:18.2f}" for g in groups))
    if k:
        sp = np.linalg.norm(res.local[sl][:, E.LOCAL_INDEX["spin0_radps"]], axis=1)
        print(f"{'':<26}  |spin| " + "  ".join(f"{np.median(sp[rec == g]):18.1f}" for g in groups))
sp = np.linalg.norm(d["local"][:, E.LOCAL_INDEX["spin0_radps"]], axis=1)
print(f"{'(all-points fit |spin|)':<26}        " + "  ".join(f"{np.median(sp[rec == g]):18.1f}" for g in groups))
# The first 0.05 s (launcher exit) left out of the early fit too.
pickle.dump({"local": res.local, "parts": list(parts)}, open("runs/diag/segments.pkl", "wb"))
print(f"done {time.time() - t0:.0f} s")
