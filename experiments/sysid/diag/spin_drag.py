"""The loop's own test of the spin_drag candidate (drag linear in the spin ratio) on all 88 MPI
throws: A, A + drag_coefficient and A + spin_drag fitted, 4-fold cross-validated and forecast by
loop.evaluate, warm from the final fit (runs/diag/final.pkl), and compared with loop._paired
exactly as a search round compares candidates."""
import os, pickle, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import ACCEPTED as A, compare, final_problem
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
compare(sets, evs, floor, rec, "A", {"Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m"})
print(f"K_S +- {np.sqrt(max(float(evs[-1].shared_cov[ks, ks]), 0)):.4f}")
print(f"done {time.time() - t0:.0f} s")
