"""The loop's own test of the spin_drag candidate (drag linear in the spin ratio) on all 88 MPI
throws: A, A + drag_coefficient and A + spin_drag fitted, 4-fold cross-validated and forecast by
loop.evaluate, warm from the final fit (runs/diag/final.pkl), and compared with loop._paired
exactly as a search round compares candidates."""
import os, pickle, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, final_problem
from ttjax.sysid import effects as E, loop

t0 = time.time()
d, traj, seg, cfg, pb, rec, n = final_problem()
shared = np.zeros(E.N_SHARED, np.float32)
shared[:len(d["shared"])] = d["shared"]          # the slots added since final_fit.py are neutral 0
sets = [A, A + ("drag_coefficient",), A + ("spin_drag",)]
evs = loop.evaluate(pb, sets, np.arange(n), cfg, warm=[(shared, d["local"])] * len(sets))
pickle.dump({"sets": sets, "evs": evs}, open("runs/diag/spin_drag.pkl", "wb"))
floor = seg.noise_floor_m
ks = E.SHARED_INDEX["drag_spin_kd_per_m"].start
ns = np.isin(rec, ["no_spin_robot_simple", "mn5008_no_spin"])
for s, ev in zip(sets, evs):
    z, gain = loop._paired(evs[0].holdout_sse, ev.holdout_sse, evs[0].count, floor)
    zf, gf = loop._paired(evs[0].forecast_sse, ev.forecast_sse, evs[0].forecast_count, floor)
    per = np.sqrt(ev.insample_sse / ev.count)
    print(f"{'+'.join(s[3:]) or 'A':<18} in-sample {ev.rmse*1e3:.2f} held-out {ev.holdout_rmse*1e3:.2f} forecast "
          f"{ev.forecast_rmse*1e3:.2f} mm | vs A: gain {gain:+.3f} z {z:.1f}, forecast gain {gf:+.3f} z {zf:.1f}, "
          f"dBIC {ev.bic - evs[0].bic:.0f} | Kd {ev.shared[E.SHARED_INDEX['drag_kd_per_m']][0]:.4f} "
          f"K_S {ev.shared[E.SHARED_INDEX['drag_spin_kd_per_m']][0]:.4f} "
          f"+- {np.sqrt(max(float(ev.shared_cov[ks, ks]), 0)):.4f}")
    print("    median per-throw RMSE by recording: " + ", ".join(
        f"{g} {np.median(per[rec == g])*1e3:.2f}" for g in np.unique(rec)))
print(f"done {time.time() - t0:.0f} s")
