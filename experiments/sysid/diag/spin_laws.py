"""What do the MPI throws want beyond the CLI's final set? (session of 2026-12-23, third)
Under the final set with bounce_scatter and bounce_spin_scatter, the topspin throws keep 3.2 mm against their
2.2 mm noise, with slow waves of +-3 mm in side and up over their flight. Here the final set, and the same +
each named effect (default spin_decay, magnus_saturation), warm from the CLI's fit.npz, on all 90 flights with
4-fold CV and the forecast, compared as a round compares them, by recording; with --parts also the in-sample
RMS before 0.1 s / before the bounce / after it and each new per-trajectory latent by recording.
Usage (repo root, after the CLI run): spin_laws.py [fit.npz, default runs/mpi_s25/fit.npz] [effect ...]
[--parts]; ~3 min a set on the 2-core VM."""
import os, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import compare, from_fit_npz
from ttjax.sysid import effects as E, loop

args = [a for a in sys.argv[1:] if a != "--parts"]
z, traj, seg, rec, cfg, pb, final, local = from_fit_npz(args[0] if args else "runs/mpi_s25/fit.npz")
idx = np.arange(traj.n_trajectories)
extra = args[1:] or ["spin_decay", "magnus_saturation"]
sets = [final] + [final + (e,) for e in extra]
evs = loop.evaluate(pb, sets, idx, cfg, warm=[(z["final_shared"], local)] * len(sets))
compare(sets, evs, seg.noise_floor_m, rec, "final", {"Kd": "drag_kd_per_m", "K_S": "drag_spin_kd_per_m", "k_M": "magnus_km"})
for ev in evs:
    name = "+".join(ev.effects[len(final):]) or "final"
    per = np.sqrt(ev.holdout_sse / np.maximum(ev.count, 1))
    print(f"  {name}: held-out / floor {ev.holdout_rmse / seg.noise_floor_m:.3f}; by recording (held-out mm) " + ", ".join(
        f"{g} {np.sqrt(ev.holdout_sse[rec == g].sum() / ev.count[rec == g].sum()) * 1e3:.2f}" for g in np.unique(rec)))
    for e in ev.effects[len(final):]:
        for slot in E.EFFECTS[e].slots:
            if slot in E.SHARED_INDEX:
                print(f"    {slot} = {np.round(ev.shared[E.SHARED_INDEX[slot]], 4).tolist()}")
if "--parts" in sys.argv:
    from ttjax.sysid import report
    t0 = np.where(traj.valid, traj.t_s, np.inf).min(1, keepdims=True)
    t = traj.t_s - t0
    for ev in evs:
        r = report.residuals(pb, ev)
        d2 = np.where(seg.inlier & traj.valid, (r ** 2).sum(-1), np.nan)
        cells = {"early (t < 0.1 s)": (t < 0.1) & (seg.segment == 0), "before the bounce": (t >= 0.1) & (seg.segment == 0),
                 "after": seg.segment >= 1}
        print(f"  {'+'.join(ev.effects[len(final):]) or 'final'} in-sample RMS by part (mm): " + ", ".join(
            f"{k} {np.sqrt(np.nanmean(d2[m])) * 1e3:.2f}" for k, m in cells.items()))
    for e in extra:
        for slot in E.EFFECTS[e].slots:
            if slot in E.LOCAL_INDEX:
                v = evs[-1].local[:, E.LOCAL_INDEX[slot]]
                for g in np.unique(rec):
                    m = rec == g
                    print(f"    {slot} {g:22s} median {np.round(np.median(v[m], 0), 4).tolist()} spread (1.48 MAD) "
                          f"{np.round(1.4826 * np.median(np.abs(v[m] - np.median(v[m], 0)), 0), 4).tolist()} fit sd "
                          f"{np.round(np.median(evs[-1].local_sd[m][:, E.LOCAL_INDEX[slot]], 0), 4).tolist()}")
