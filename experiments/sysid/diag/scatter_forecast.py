"""Why does bounce_scatter (a per-throw tilt of the bounce's contact normal) cut MPI's held-out error
by ~45 % but make the forecast worse? (session of 2026-12-23) The set the search had reached when
it screened it (round 9), fitted on all 90 flights, then the same + bounce_scatter warm from it:
the shared values side by side, the fitted spins, and the forecast error by recording. Run from the
repo root; ~6 min on the 2-core VM."""
import os, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import mpi_flights
from ttjax import ball
from ttjax.sysid import effects as E, loop

SET = tuple(sys.argv[1].split(",")) if len(sys.argv) > 1 else (
    "table_friction", "restitution_speed", "magnus_spin", "spin_drag", "sensor_strain", "magnus_strength", "table_tilt")
traj, seg, rec, cfg, pb = mpi_flights()
idx = np.arange(traj.n_trajectories)
base = loop.evaluate(pb, [SET], idx, cfg)[0]
with_bs = loop.evaluate(pb, [SET + ("bounce_scatter",)], idx, cfg, warm=[(base.shared, base.local)])[0]
z, gain, zf, gf = loop._compare(base, with_bs, seg.noise_floor_m)
print(f"set {SET}\n  in-sample {base.rmse*1e3:.2f} -> {with_bs.rmse*1e3:.2f}, held-out {base.holdout_rmse*1e3:.2f} -> "
      f"{with_bs.holdout_rmse*1e3:.2f} (gain {gain:+.3f} z {z:.1f}), forecast {base.forecast_rmse*1e3:.2f} -> "
      f"{with_bs.forecast_rmse*1e3:.2f} (gain {gf:+.3f} z {zf:.1f})")
fs = E.free_masks(SET + ("bounce_scatter",))[0]
for slot in E.SHARED_SLOTS:
    sl = E.SHARED_INDEX[slot.name]
    if fs[sl].any():
        print(f"  {slot.name:34s} {np.round(base.shared[sl], 4).tolist()} -> {np.round(with_bs.shared[sl], 4).tolist()}")
spin = E.LOCAL_INDEX["spin0_radps"]; tilt = E.LOCAL_INDEX[ball.TABLE_NORMAL_TILT]
for g in np.unique(rec):
    m = rec == g
    fc0 = np.sqrt(base.forecast_sse[m].sum() / max(base.forecast_count[m].sum(), 1)) * 1e3
    fc1 = np.sqrt(with_bs.forecast_sse[m].sum() / max(with_bs.forecast_count[m].sum(), 1)) * 1e3
    ho0 = np.sqrt(base.holdout_sse[m].sum() / base.count[m].sum()) * 1e3
    ho1 = np.sqrt(with_bs.holdout_sse[m].sum() / with_bs.count[m].sum()) * 1e3
    print(f"  {g:22s} n {m.sum():2d} held-out {ho0:.2f} -> {ho1:.2f} forecast {fc0:.1f} -> {fc1:.1f} mm | spin median "
          f"{np.round(np.median(base.local[m][:, spin], 0)).tolist()} -> {np.round(np.median(with_bs.local[m][:, spin], 0)).tolist()} "
          f"| tilt mean {np.round(with_bs.local[m][:, tilt].mean(0)*1e3, 1).tolist()} sd {np.round(with_bs.local[m][:, tilt].std(0)*1e3, 1).tolist()} mrad")

# The forecast again, variant by variant (loop.evaluate's forecast stage written out): the tilt
# started at 0 or at the other folds' mean, the spin prior and starts from the fit with or without
# the tilt.
from ttjax.sysid.loop import _spin_axis_prior, _fold_means, _sse
f, k = pb.fitter, cfg.folds
data = pb.data
fold = pb.folds[idx]
fsm, flm = E.free_masks(SET + ("bounce_scatter",))
kw = dict(lo=pb.lo, hi=pb.hi, local_lo=pb.local_lo, local_hi=pb.local_hi)
theta_cv = f.fold_shared(with_bs.shared[None], with_bs.local, data, fsm[None], flm[None], pb.inlier, seg.noise_floor_m,
                         np.zeros(len(idx), int), fold, k, lo=pb.lo, hi=pb.hi,
                         local_prior=loop._tilt_prior(np.broadcast_to(flm, (len(idx), E.N_LOCAL)), seg.noise_floor_m, cfg))
late = (pb.late & pb.forecast_ok[:, None]).astype(np.float32)
for spins_from, tilt_start in (("with tilt", "fold mean"), ("with tilt", "zero"), ("without tilt", "zero"),
                               ("without tilt", "fold mean")):
    src = with_bs if spins_from == "with tilt" else base
    prior = _spin_axis_prior(pb, src.local, idx, np.zeros(len(idx), int), fold)
    start = pb.local_init.copy()
    known = np.all(np.isfinite(pb.early_local), axis=1)
    start[known] = pb.early_local[known]
    start[:, spin] = prior[0][:, spin]
    start[:, tilt] = _fold_means(with_bs.local[:, tilt], fold, np.zeros(len(idx), int), k) if tilt_start == "fold mean" else 0.0
    fc = f.fit(theta_cv, start, data, np.zeros((k, E.N_SHARED), bool), np.repeat(flm[None], k, 0), np.zeros(len(idx)),
               pb.early, seg.noise_floor_m, group=fold, max_iterations=cfg.iterations_forecast, uncertainties=False,
               local_prior=prior, **kw)
    sse, cnt = _sse(pb, idx, theta_cv[fold], fc.local, late)
    per = {g: round(float(np.sqrt(sse[rec == g].sum() / max(cnt[rec == g].sum(), 1)) * 1e3), 1) for g in np.unique(rec)}
    print(f"  forecast, spin prior from the fit {spins_from}, tilt from {tilt_start}: "
          f"{np.sqrt(sse.sum() / cnt.sum()) * 1e3:.2f} mm {per}")

# Which throws carry the forecast's change? Per throw, its forecast RMS under each set.
fc0 = np.sqrt(base.forecast_sse / np.maximum(base.forecast_count, 1)) * 1e3
fc1 = np.sqrt(with_bs.forecast_sse / np.maximum(with_bs.forecast_count, 1)) * 1e3
d = fc1 - fc0
print("  throws whose forecast changes most (mm, without -> with the tilt), their recording, bounce time, tilt (mrad):")
t_b = seg.first_table_impact_t_s()
for i in np.argsort(-np.abs(d))[:10]:
    print(f"    {traj.traj_id[i]:8s} {rec[i]:22s} {fc0[i]:7.1f} -> {fc1[i]:7.1f}  first bounce {t_b[i]:.3f} s  "
          f"points late {int(with_bs.forecast_count[i])}  tilt {np.round(with_bs.local[i, tilt] * 1e3, 1).tolist()}")
print(f"  median per-throw change {np.median(d):+.2f} mm; throws worse by > 5 mm: {(d > 5).sum()}, better by > 5 mm: {(d < -5).sum()}")

# The folds' theta (one Gauss-Newton step from the all-trajectory fit, loop.evaluate's CV) against
# the all-trajectory theta itself, for both sets: does the fold step or the set move the forecast?
theta_cv0 = f.fold_shared(base.shared[None], base.local, data, E.free_masks(SET)[0][None], E.free_masks(SET)[1][None],
                          pb.inlier, seg.noise_floor_m, np.zeros(len(idx), int), fold, k, lo=pb.lo, hi=pb.hi)
for name, ev, th_cv, flx in (("without tilt", base, theta_cv0, E.free_masks(SET)[1]), ("with tilt", with_bs, theta_cv, flm)):
    free = E.free_masks(ev.effects)[0]
    print(f"  {name}: fold steps, largest |theta_k - theta| / sd per fold: " + ", ".join(
        f"{np.max(np.abs(th_cv[j] - ev.shared)[free] / np.sqrt(np.clip(np.diag(ev.shared_cov), 1e-30, None))[free]):.1f}"
        for j in range(k)))
    for th, tag in ((th_cv[fold], "fold theta"), (np.broadcast_to(ev.shared, (len(idx), E.N_SHARED)), "all-90 theta")):
        prior = _spin_axis_prior(pb, ev.local, idx, np.zeros(len(idx), int), fold)
        start = pb.local_init.copy()
        start[known] = pb.early_local[known]
        start[:, spin] = prior[0][:, spin]
        start[:, tilt] = 0.0
        grp = np.arange(len(idx))
        fc = f.fit(np.asarray(th), start, data, np.zeros((len(idx), E.N_SHARED), bool), np.repeat(flx[None], len(idx), 0),
                   np.zeros(len(idx)), pb.early, seg.noise_floor_m, group=grp, max_iterations=cfg.iterations_forecast,
                   uncertainties=False, local_prior=prior, **kw)
        sse, cnt = _sse(pb, idx, np.asarray(th), fc.local, late)
        per = {str(g): round(float(np.sqrt(sse[rec == g].sum() / max(cnt[rec == g].sum(), 1)) * 1e3), 1) for g in np.unique(rec)}
        print(f"    forecast with the {tag}: {np.sqrt(sse.sum() / cnt.sum()) * 1e3:.2f} mm {per}")
