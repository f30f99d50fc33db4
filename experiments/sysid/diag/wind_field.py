"""Air moving unevenly (candidate wind_field, session 21): the launcher's first 0.12 s show less drag
in every setting (forces.py), and a uniform wind fitted on all flights lowers the held-out error but
makes the forecast worse (the search removes it on all 90). A wind that changes over the room, to
first order (wind + G p), is what a launcher's jet or a draught would be. G = the search's final set,
then G + wind and G + wind_field warm from G's fit on all flights, 4-fold cross-validated and
forecast by loop.evaluate, compared with loop._paired as a search round compares."""
import os, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import compare, mpi_flights
from ttjax import ball
from ttjax.sysid import effects as E, loop

t0 = time.time()
traj, seg, rec, cfg, pb = mpi_flights()
idx = np.arange(traj.n_trajectories)
# The search without the field (taken in round 1 it stands in for the missing table friction: the
# greedy path goes astray), then the field on top of its final set.
_candidates = loop._candidates
loop._candidates = lambda current: [n for n in _candidates(current) if n != "wind_field"]
res = loop.search(pb, cfg, log=print)
loop._candidates = _candidates
ev0 = res["final"]
print(f"search: {ev0.effects}, {time.time() - t0:.0f} s")
base = tuple(e for e in ev0.effects if e not in ("wind", "wind_field"))
sets = [base, base + ("wind",), base + ("wind_field",)]
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(ev0.shared, ev0.local)] * len(sets))
compare(sets, evs, seg.noise_floor_m, rec, "final", {
    "mu": "table_friction", "Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m"})
for s, ev in zip(sets, evs):
    print("+".join(s[len(base):]) or "final", "wind", np.round(ev.shared[E.SHARED_INDEX["wind_mps"]], 3),
          "G", np.round(ev.shared[E.SHARED_INDEX[ball.WIND_GRADIENT]].reshape(3, 3), 3).tolist())
print(f"done {time.time() - t0:.0f} s")
