"""The loop's own test of the contact/lift pair the bounce readings point at (session of
2026-12-17): on the MPI throws the tangential speed a no-spin ball loses at its bounce exceeds
Coulomb's rolling cap (0.4 |u| for a shell) by ~16 %, and the post-bounce lift is about half of
k_M w for the spin that momentum conservation gives (grip_lift notes in NOTES.md). F, the final
set of the committed report, is fitted on all throws (as the CLI prepares them: auto frame, cut
at unmodelled impacts) by the loop's own search, then F + table_grip, + magnus_saturation, + both (and + both
+ magnus_strength) warm from it, 4-fold cross-validated and forecast by loop.evaluate and compared
with loop._paired as a search round compares them."""
import os, pickle, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import compare, mpi_flights
from ttjax.sysid import loop

F = ("table_friction", "restitution_speed", "magnus_spin", "spin_drag")
t0 = time.time()
traj, seg, rec, cfg, pb = mpi_flights()
n = traj.n_trajectories
idx = np.arange(n)
# The loop's own path to F (greedy rounds with its spin starts on the search subset, then
# every throw's own quantities under those shared values): a cold fit of F stops at mu = 0.
res = loop.search(pb, cfg, log=print)
assert res["final"].effects == F, res["final"].effects
ev0 = res["final"]
local = ev0.local
os.makedirs("runs/diag", exist_ok=True)
with open("runs/diag/F_fit.pkl", "wb") as f:        # F's (shared, local) for post_bounce.py
    pickle.dump((ev0.shared, ev0.local), f)
print(f"F warm-up {time.time() - t0:.0f} s")
sets = [F, F + ("table_grip",), F + ("magnus_saturation",), F + ("table_grip", "magnus_saturation"),
        F + ("table_grip", "magnus_saturation", "magnus_strength")]
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(ev0.shared, local)] * len(sets))
floor = seg.noise_floor_m
compare(sets, evs, floor, rec, "F", {"mu": "table_friction", "e0": "table_restitution",
                                       "slope": "table_restitution_slope_s_per_m",
                                       "e_t": "table_tangential_restitution", "c": "magnus_saturation",
                                       "kM": "magnus_km", "Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m"})
print(f"done {time.time() - t0:.0f} s")
