"""Is the normal offset's 0.8 mm a local minimum of the laws' fit? (session of 2026-12-23, later) The spin
changes that bounce_spin_scatter reads (spin_scatter.py) say the no-spin throws leave the table with ~50-65
rad/s less topspin than the laws give; a normal force ~3 mm ahead of the centre takes that much off a sliding
bounce without touching its speed (NOTES, 2026-12-19). The report's laws (bounce_scatter off), warm from the
CLI's fit.npz, fitted again from the fitted offset and from D = 2, 3 and 4 mm, on all 90 flights with 4-fold CV
and the forecast. Run from the repo root; ~4 min on the 2-core VM."""
import os, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import compare, from_fit_npz
from ttjax import ball
from ttjax.sysid import effects as E, loop

z, traj, seg, rec, cfg, pb, final, local = from_fit_npz(sys.argv[1] if len(sys.argv) > 1 else "runs/mpi_s24/fit.npz")
laws = tuple(e for e in final if not E.EFFECTS[e].last_resort)
for slot in E.scatter_slots(tuple(str(e) for e in z["final_effects"])):
    local[:, E.LOCAL_INDEX[slot]] = 0.0
starts = []
d = E.SHARED_INDEX[ball.TABLE_NORMAL_OFFSET]
for d_mm in (None, 2.0, 3.0, 4.0):
    sh = z["final_shared"].astype(np.float32).copy()
    if d_mm is not None:
        sh[d] = d_mm / 1000
    starts.append((sh, local))
idx = np.arange(traj.n_trajectories)
evs = loop.evaluate(pb, [laws] * len(starts), idx, cfg, warm=starts)
for (sh, _), ev in zip(starts, evs):
    print(f"from D {sh[d][0]*1e3:.1f} mm:", end=" ")
    compare([laws, laws], [evs[0], ev], seg.noise_floor_m, rec, "from the fit",
            {"D": ball.TABLE_NORMAL_OFFSET, "mu": "table_friction", "e0": "table_restitution",
             "slope": ball.TABLE_RESTITUTION_SLOPE, "Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m"})
