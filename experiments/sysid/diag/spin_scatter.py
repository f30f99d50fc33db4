"""Does the bounce's spin scatter too? (session of 2026-12-23, later) decouple.py: each MPI flight cut at its
first bounce, each side its own state and spin under the final laws, fits to 2.08 mm (before 2.39, after
1.47 mm, against 3.33 / 3.35 joined). Here the report's final set, and the same + bounce_spin_scatter (each
throw's bounces add their own spin change), warm from the CLI's fit.npz, on all 90 flights with 4-fold CV
and the forecast, compared as a round compares them; the fitted spin changes by recording, their spread
and how much of them the incoming velocity explains. Run from the repo root; ~4 min on the 2-core VM."""
import os, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import compare, from_fit_npz
from ttjax import ball
from ttjax.sysid import effects as E, loop, report

z, traj, seg, rec, cfg, pb, final, local = from_fit_npz(sys.argv[1] if len(sys.argv) > 1 else "runs/mpi_s24/fit.npz")
idx = np.arange(traj.n_trajectories)
sets = [final, final + ("bounce_spin_scatter",)]
if "--laws-only" in sys.argv: sets = [tuple(e for e in final if e != "bounce_scatter")] + sets
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(z["final_shared"], local)] * len(sets))
compare(sets, evs, seg.noise_floor_m, rec, "final", {"Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m", "mu": "table_friction"})
for ev in evs:
    print(f"  {'+'.join(ev.effects[len(final):]) or 'final'}: held-out / floor {ev.holdout_rmse / seg.noise_floor_m:.2f}")
kick = E.LOCAL_INDEX[ball.TABLE_SPIN_KICK]
k, sd = evs[-1].local[:, kick], evs[1].local_sd[:, kick]
for g in np.unique(rec):
    m = rec == g
    print(f"  {g:22s} n {m.sum():2d} spin change median {np.round(np.median(k[m], 0), 1).tolist()} spread "
          f"{np.round(1.4826 * np.median(np.abs(k[m] - np.median(k[m], 0)), 0), 1).tolist()} fit sd "
          f"{np.round(np.median(sd[m], 0), 1).tolist()} rad/s")
print("  r2 of the spin change on the initial velocity:", np.round(report._r2_on(k, evs[-1].local[:, E.LOCAL_INDEX['vel0_mps']]), 2))
rk = E.LOCAL_INDEX[ball.TABLE_RESTITUTION_KICK]
for ev in evs[-2:]:
    print(f"  {ev.effects[-1]}: restitution change by recording (median, spread): " + ", ".join(
        f"{g} {np.median(ev.local[rec == g, rk]):+.4f} {1.4826 * np.median(np.abs(ev.local[rec == g, rk] - np.median(ev.local[rec == g, rk]))):.4f}"
        for g in np.unique(rec)))
