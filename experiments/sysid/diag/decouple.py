"""Is it the bounce that ties the MPI throws' two flights together wrongly? (session of 2026-12-23, later)
Each flight cut at its first table bounce into two trajectories, each with its own state and spin, fitted
under the report's final laws (shared values from the CLI's fit.npz, held), from several spin starts; then
the same with the laws free too. Against the final model's own error on the same points (joined across
the bounce) and the noise of each side. Run from the repo root after the CLI run that wrote fit.npz
(default runs/mpi_s24/fit.npz); ~3 min on the 2-core VM."""
import dataclasses, os, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
from _common import mpi_flights
from ttjax.sysid import effects as E, loop, segment

z = np.load(sys.argv[1] if len(sys.argv) > 1 else "runs/mpi_s24/fit.npz")
traj, seg, rec, cfg, _ = mpi_flights()
cfg = dataclasses.replace(cfg, fit_dt_s=loop.auto_fit_step(traj))
assert tuple(traj.traj_id) == tuple(str(t) for t in z["traj_id"])
tb = seg.first_table_impact_t_s()
parts, side, rec_p, joined_err = [], [], [], []
r_final = np.where(seg.inlier[..., None], z["final_pred_m"] - traj.pos_m, 0.0)
for i in range(traj.n_trajectories):
    if not np.isfinite(tb[i]):
        continue
    for k, m in enumerate((traj.valid[i] & (traj.t_s[i] < tb[i] - 0.004), traj.valid[i] & (traj.t_s[i] > tb[i] + 0.004))):
        if (m & seg.inlier[i]).sum() < 15:
            continue
        parts.append((i, m, f"{traj.traj_id[i]}|{k}")); side.append(k); rec_p.append(rec[i])
        mm = m & seg.inlier[i]
        joined_err.append(((r_final[i][mm] ** 2).sum(), mm.sum()))
side, rec_p, joined_err = np.array(side), np.array(rec_p), np.array(joined_err)
pt = traj.pieces(parts)
ps = segment.segment(pt)
pb = loop.prepare(pt, ps, cfg)
laws = tuple(e for e in z["final_effects"] if e != "bounce_scatter")
fs, fl = E.free_masks(laws)
shared = z["final_shared"].astype(np.float32)
data = pb.data
f = pb.fitter
kw = dict(lo=pb.lo, hi=pb.hi, local_lo=pb.local_lo, local_hi=pb.local_hi)
n = pt.n_trajectories
early = f.fit(shared, pb.local_init, data, np.zeros(E.N_SHARED, bool), E.free_masks(())[1], np.zeros(n), pb.inlier,
              ps.noise_floor_m, max_iterations=20, **kw)
spin = E.LOCAL_INDEX["spin0_radps"]
best_cost, best_local = np.full(n, np.inf), None
for s0 in ([0, 0, 0], [60, 0, 0], [-60, 0, 0], [150, 0, 0], [-150, 0, 0], [0, 60, 0], [0, -60, 0]):
    start = early.local.copy(); start[:, spin] = s0
    res = f.fit(shared, start, data, np.zeros(E.N_SHARED, bool), fl, np.zeros(n), pb.inlier, ps.noise_floor_m,
                max_iterations=40, uncertainties=False, **kw)
    sse, cnt = loop._sse(pb, np.arange(n), np.broadcast_to(shared, (n, E.N_SHARED)), res.local, pb.inlier)
    better = sse < best_cost
    best_cost = np.where(better, sse, best_cost)
    best_local = res.local if best_local is None else np.where(better[:, None], res.local, best_local)
_, cnt = loop._sse(pb, np.arange(n), np.broadcast_to(shared, (n, E.N_SHARED)), best_local, pb.inlier)
print(f"{n} flights ({(side == 0).sum()} before, {(side == 1).sum()} after a first bounce); laws {laws}")
print("RMS (mm) by recording and side: the final model joined across the bounce | each side its own state and spin "
      "under the final laws | that side's noise")
for g in np.unique(rec_p):
    for k in (0, 1):
        m = (rec_p == g) & (side == k)
        if not m.any():
            continue
        j = np.sqrt(joined_err[m, 0].sum() / joined_err[m, 1].sum()) * 1e3
        own = np.sqrt(best_cost[m].sum() / cnt[m].sum()) * 1e3
        print(f"  {g:22s} {'before' if k == 0 else 'after ':6s} n {m.sum():2d}: {j:.2f} | {own:.2f}")
for k in (0, 1):
    m = side == k
    sig, fl_k, _ = segment._noise(pt, ps.inlier & m[:, None], ps.segment)
    print(f"  all {'before' if k == 0 else 'after '}: {np.sqrt(joined_err[m, 0].sum() / joined_err[m, 1].sum())*1e3:.2f} | "
          f"{np.sqrt(best_cost[m].sum() / cnt[m].sum())*1e3:.2f} | noise {fl_k*1e3:.2f}")
print(f"  all: {np.sqrt(joined_err[:, 0].sum() / joined_err[:, 1].sum())*1e3:.2f} | {np.sqrt(best_cost.sum() / cnt.sum())*1e3:.2f}")
# The laws free as well, each side still its own state and spin
res = f.fit(shared, best_local, data, fs, fl, np.ones(n), pb.inlier, ps.noise_floor_m, max_iterations=40, **kw)
sse, cnt = loop._sse(pb, np.arange(n), np.broadcast_to(res.shared[0], (n, E.N_SHARED)), res.local, pb.inlier)
print(f"laws free too: all {np.sqrt(sse.sum() / cnt.sum())*1e3:.2f} mm; before {np.sqrt(sse[side==0].sum()/cnt[side==0].sum())*1e3:.2f}, "
      f"after {np.sqrt(sse[side==1].sum()/cnt[side==1].sum())*1e3:.2f}")
for slot in E.SHARED_SLOTS:
    sl = E.SHARED_INDEX[slot.name]
    if fs[sl].any():
        print(f"  {slot.name:34s} {np.round(shared[sl], 4).tolist()} -> {np.round(res.shared[0][sl], 4).tolist()}")
sp = res.local[:, spin]
for g in np.unique(rec_p):
    for k in (0, 1):
        m = (rec_p == g) & (side == k)
        if m.any():
            print(f"  spin {g:22s} {'before' if k == 0 else 'after '} median {np.round(np.median(sp[m], 0)).tolist()} "
                  f"spread {np.round(1.4826 * np.median(np.abs(sp[m] - np.median(sp[m], 0)), 0)).tolist()} rad/s")
np.savez("runs/diag/decouple.npz", side=side, rec=rec_p, local_fixed=best_local, local_free=res.local, shared_free=res.shared[0])
