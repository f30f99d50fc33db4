"""Where the fitted model leaves the MPI throws after their bounce (session of 2026-12-18): F + table_grip
(the committed report's final set) is fitted on all 90 flights, warm from runs/diag/F_fit.pkl (written by
grip_lift.py), and bounce_map.py's model-free flight fit (own state at the bounce, drag Kd and lift
vector L per side) is run twice per throw: on the measured positions and on the fitted model's own
prediction at the same times. Printed per recording: medians, data/model, of the state at the bounce
and of L (1/s) and Kd (1/m) before and after it. Run from the repo root after grip_lift.py; 100 s."""
import csv, os, pickle, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import DATA, META
from ttjax.sysid import effects as E, frame, io, loop, segment

if not os.path.exists("runs/diag/F_fit.pkl"):
    sys.exit("runs/diag/F_fit.pkl: not found; run experiments/sysid/diag/grip_lift.py first")
loop.use_compilation_cache()
traj = io.load_csv(DATA)
seg = segment.segment(traj)
traj, seg, _ = frame.to_world(traj, seg)
traj, seg, _ = segment.split_at_unmodelled(traj, seg)
with open(META) as f:
    rec_of = {m["traj_id"]: m["recording"] for m in csv.DictReader(f)}
rec = np.array([rec_of[t.split("/")[0]] for t in traj.traj_id])
cfg = loop.LoopConfig()
pb = loop.prepare(traj, seg, cfg)
n = traj.n_trajectories
with open("runs/diag/F_fit.pkl", "rb") as f:
    shared, local = pickle.load(f)
G = ("table_friction", "restitution_speed", "magnus_spin", "spin_drag", "table_grip")
ev = loop.evaluate(pb, [G], np.arange(n), cfg, warm=[(shared, local)], cross_validate=False)[0]
print(f"F + table_grip: in-sample {ev.rmse * 1e3:.2f} mm, e_t {ev.shared[E.SHARED_INDEX['table_tangential_restitution']][0]:.3f}")
pred = pb.data["pos_m"] + np.asarray(pb.fitter.residuals(ev.shared, ev.local, pb.data))
import bounce_map as bm  # noqa: E402  (switches JAX to float64: after the float32 fit above)
from scipy.optimize import least_squares  # noqa: E402


def flight(tt, pp, back):
    c, *_ = np.linalg.lstsq(np.vander(tt, 3), pp, rcond=None)
    return least_squares(lambda x: np.asarray(bm.res[back](x, tt, pp)), np.r_[c[2], c[1], np.zeros(3), 0.1],
                         jac=lambda x: np.asarray(bm.jac[back](x, tt, pp)), method="lm").x


out = {}
for i in range(n):
    table = np.isfinite(seg.impact_t_s[i]) & seg.impact_is_table[i]
    if not table.any():
        continue
    k0 = np.flatnonzero(table)[0]
    tb = seg.impact_t_s[i][k0]
    m = seg.inlier[i] & traj.valid[i]
    t, sg = traj.t_s[i][m], seg.segment[i][m]
    sides = ((sg == k0) & (t > 0.05) & (t < tb - 0.004), (sg == k0 + 1) & (t > tb + 0.004))
    if sides[0].sum() < 12 or sides[1].sum() < 12:
        continue
    out.setdefault(rec[i], []).append([[flight(t[sel] - tb, P[sel], back) for sel, back in zip(sides, (True, False))]
                                       for P in (traj.pos_m[i][m], pred[i][m])])
names = ("vx", "vy", "vz", "Lx", "Ly", "Lz", "Kd")
for g, v in out.items():
    v = np.median(np.array(v), 0)          # (data/model, before/after, 10)
    print(f"{g} ({len(out[g])} throws), data/model:")
    for s, side in enumerate(("before", "after")):
        print(f"  {side:6s} " + "  ".join(f"{nm} {v[0, s, j + 3]:+.3f}/{v[1, s, j + 3]:+.3f}" for j, nm in enumerate(names)))
