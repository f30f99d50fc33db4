import os, sys, time, pickle
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, mpi_problem
from ttjax.sysid import loop, effects as E
t0=time.time()
traj, seg, cfg, pb = mpi_problem()
idx = np.arange(traj.n_trajectories)
base = loop.evaluate(pb, [()], idx, cfg, cross_validate=False)[0]
local = loop._own_quantities(pb, cfg, loop.evaluate(pb,[A],idx,cfg,warm=[(base.shared, base.local)],cross_validate=False)[0], base.local, idx, log=print)
evA = loop.evaluate(pb, [A], idx, cfg, warm=[(None or loop.evaluate(pb,[A],idx,cfg,warm=[(base.shared, base.local)],cross_validate=False,iterations=1)[0].shared, local)], cross_validate=False)[0]
print("A", evA.rmse, time.time()-t0, flush=True)
extra = [("drag_coefficient",), ("wind",), ("table_tilt",), ("clock_rate",), ("magnus_strength",), ("spin_decay",),
         ("drag_coefficient","wind","table_tilt","table_height","clock_rate","magnus_strength","spin_decay","gravity","linear_drag","sensor_scale")]
sets = [A + e for e in extra]
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(evA.shared, evA.local)]*len(sets), cross_validate=False)
for s, ev in zip(sets, evs): print(s[3:], f"{ev.rmse*1e3:.2f} mm", {k: np.round(ev.shared[v],4).tolist() for k,v in E.SHARED_INDEX.items()}, flush=True)
out = {"A": evA, "sets": sets, "evs": evs, "base": base}
res = {}
for name, ev in [("A", evA)] + [(s[3:], e) for s, e in zip(sets, evs)]:
    r = pb.fitter.residuals(ev.shared, ev.local, pb.data)
    res[name] = r
pickle.dump({"res": res, "shared": {k: v.shared for k, v in [("A", evA)]+list(zip([s[3:] for s in sets], evs))},
             "local": {k: v.local for k, v in [("A", evA)]+list(zip([s[3:] for s in sets], evs))},
             "t": traj.t_s, "pos": traj.pos_m, "inlier": seg.inlier, "valid": traj.valid, "impact_t": seg.impact_t_s,
             "impact_table": seg.impact_is_table, "floor": seg.noise_floor_m, "sigma": seg.noise_sigma_m}, open("runs/diag/fitsets.pkl","wb"))
print("done", time.time()-t0)
