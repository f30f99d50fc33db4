"""Why does bounce_scatter (a per-throw tilt of the bounce's contact normal) cut MPI's held-out error
by ~45 % but make the forecast worse? (session of 2026-12-23) The set the search had reached when
it screened it (round 9), fitted on all 90 flights, then the same + bounce_scatter warm from it:
the shared values side by side, the fitted spins, the forecast error by recording and the throws whose
forecast moves most. Run from the repo root; ~2 min on the 2-core VM.

NOTES.md (2026-12-23) has what it printed while the tilts were fitted alongside the laws (forecast
35.8 -> 54.6 mm), with variants since removed (the tilt's forecast start at the other folds' mean, the
spins' prior from either fit, the folds' theta against the all-trajectory one). loop.evaluate now fits
a set with bounce_scatter in two stages (the laws without it, then the throws' quantities with it) and
forecasts with the laws': run again so (49 s), held-out 4.87 -> 2.99 mm, forecast 35.84 -> 36.07 mm,
the shared values within round-off, no throw's forecast moved by more than 2 mm."""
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
