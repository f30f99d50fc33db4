"""The normal force ahead of the centre (candidate table_normal_offset, session of 2026-12-19, late):
the bounce readings of bounce_map.py (no-spin throws lose 12-16 % more speed along the table than a
rigid shell's rolling cap, and leave with about half the lift of the spin a rigid shell's angular
momentum gives) are what a torque D J_n of a normal force D ahead of the centre does. G, the final set
of the committed report, found by the loop's own search on the MPI throws, then G + table_normal_offset
and F (G without table_grip) + table_normal_offset warm from G's fit on all flights, 4-fold
cross-validated and forecast by loop.evaluate, compared with loop._paired as a search round compares."""
import os, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import compare, mpi_flights
from ttjax import ball
from ttjax.sysid import loop

F = ("table_friction", "restitution_speed", "magnus_spin", "spin_drag")
G = F + ("table_grip",)
t0 = time.time()
traj, seg, rec, cfg, pb = mpi_flights()
idx = np.arange(traj.n_trajectories)
res = loop.search(pb, cfg, log=print)
ev0 = res["final"]
print(f"search: {ev0.effects}, {time.time() - t0:.0f} s")
base = ev0.effects
sets = [base, base + ("table_normal_offset",)]
if "table_grip" in base:
    sets.append(tuple(e for e in base if e != "table_grip") + ("table_normal_offset",))
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(ev0.shared, ev0.local)] * len(sets))
compare(sets, evs, seg.noise_floor_m, rec, "final", {
    "mu": "table_friction", "e0": "table_restitution", "slope": ball.TABLE_RESTITUTION_SLOPE,
    "e_t": ball.TABLE_GRIP, "D": ball.TABLE_NORMAL_OFFSET, "Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m"})
print(f"done {time.time() - t0:.0f} s")
