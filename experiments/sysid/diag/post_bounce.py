"""Where the fitted model leaves the MPI throws after their bounce (session of 2026-12-18): F + table_grip
(the committed report's final set) is fitted on all 90 flights, warm from runs/diag/F_fit.pkl (written by
grip_lift.py), and bounce_map.py's model-free flight fit (own state at the bounce, drag Kd and lift
vector L per side) is run twice per throw: on the measured positions and on the fitted model's own
prediction at the same times. Printed per recording: medians, data/model, of the state at the bounce
and of L (1/s) and Kd (1/m) before and after it. Run from the repo root after grip_lift.py; 100 s."""
import os, pickle, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import mpi_flights
from ttjax.sysid import effects as E, loop

if not os.path.exists("runs/diag/F_fit.pkl"):
    sys.exit("runs/diag/F_fit.pkl: not found; run experiments/sysid/diag/grip_lift.py first")
traj, seg, rec, cfg, pb = mpi_flights()
n = traj.n_trajectories
with open("runs/diag/F_fit.pkl", "rb") as f:
    shared, local = pickle.load(f)
G = ("table_friction", "restitution_speed", "magnus_spin", "spin_drag", "table_grip")
ev = loop.evaluate(pb, [G], np.arange(n), cfg, warm=[(shared, local)], cross_validate=False)[0]
print(f"F + table_grip: in-sample {ev.rmse * 1e3:.2f} mm, e_t {ev.shared[E.SHARED_INDEX['table_tangential_restitution']][0]:.3f}")
pred = pb.data["pos_m"] + np.asarray(pb.fitter.residuals(ev.shared, ev.local, pb.data))
from bounce_map import bounce_sides, fit_flight  # noqa: E402  (switches JAX to float64: after the float32 fit above)

out = {}
for i in range(n):
    found = bounce_sides(traj, seg, i, 0.05, 12, 12)
    if found is None:
        continue
    tb, m, sides = found
    t = traj.t_s[i][m]
    out.setdefault(rec[i], []).append([[fit_flight(t[sel] - tb, P[sel], back) for sel, back in zip(sides, (True, False))]
                                       for P in (traj.pos_m[i][m], pred[i][m])])
names = ("vx", "vy", "vz", "Lx", "Ly", "Lz", "Kd")
for g, v in out.items():
    v = np.median(np.array(v), 0)          # (data/model, before/after, 10)
    print(f"{g} ({len(out[g])} throws), data/model:")
    for s, side in enumerate(("before", "after")):
        print(f"  {side:6s} " + "  ".join(f"{nm} {v[0, s, j + 3]:+.3f}/{v[1, s, j + 3]:+.3f}" for j, nm in enumerate(names)))
