"""Where the MPI residual under the report's final set lies (session of 2026-12-23, later).
Reads the CLI's fit.npz (`ttjax sysid ... --out DIR` writes it; default DIR runs/mpi_s24) and cuts the final
residual by time since the first detection, by time from the first bounce, by recording and by axis of the
flight frame; how much of each flight segment's residual a smooth curve (a polynomial per axis) takes; the
residual's autocorrelation per axis; and the part common to the throws of a recording at the same time.
Run from the repo root; a few seconds."""
import csv, sys
import numpy as np

path = sys.argv[1] if len(sys.argv) > 1 else "runs/mpi_s24/fit.npz"
z = np.load(path)
META = "data/real/mpi_launcher_meta.csv"
with open(META) as f:
    rec_of = {m["traj_id"]: m["recording"] for m in csv.DictReader(f)}
tid = z["traj_id"]
rec = np.array([rec_of[str(t).split("/")[0]] for t in tid])
t_s, pos, inl, segm = z["t_s"], z["pos_m"], z["inlier"], z["segment"]
valid = np.isfinite(pos).all(-1) & inl
r = (z["final_pred_m"] - pos).astype(np.float64)
r = np.where(valid[..., None], r, 0.0)
d2 = (r ** 2).sum(-1)
t0 = np.where(valid, t_s, np.inf).min(1, keepdims=True)
t = t_s - t0
print(f"final {list(z['final_effects'])}: RMS {np.sqrt(d2[valid].mean())*1e3:.2f} mm, floor {float(z['noise_floor_m'])*1e3:.2f}")
def rms(m):
    return np.sqrt(d2[m].mean()) * 1e3 if m.any() else float("nan")
print("RMS by time since the first detection (mm): " + ", ".join(
    f"{a:.2f}-{b:.2f} s {rms(valid & (t >= a) & (t < b)):.2f}" for a, b in
    [(0, .03), (.03, .06), (.06, .1), (.1, .2), (.2, .3), (.3, .4), (.4, .5), (.5, .6), (.6, .8), (.8, 1.0), (1.0, 2)]))
first_seg1 = np.where(valid & (segm >= 1), t_s, np.inf).min(1)
tau = t_s - first_seg1[:, None]
print("RMS by time from the first impact (mm): " + ", ".join(
    f"{a:+.2f}..{b:+.2f} s {rms(valid & (tau >= a) & (tau < b)):.2f}" for a, b in
    [(-1, -.3), (-.3, -.15), (-.15, -.05), (-.05, 0), (0, .05), (.05, .15), (.15, .3), (.3, 1)]))
dt = np.diff(t_s, axis=1, prepend=np.nan)
v = np.gradient(z["final_pred_m"], axis=1) / np.gradient(t_s, axis=1)[..., None]
e1 = v / np.linalg.norm(v, axis=-1, keepdims=True)
e2 = np.cross(e1, [0, 0, 1.0]); e2 /= np.linalg.norm(e2, axis=-1, keepdims=True)
e3 = np.cross(e2, e1)
rf = np.stack([(r * e).sum(-1) for e in (e1, e2, e3)], -1)
ok = valid & np.isfinite(rf).all(-1)
print("world-axis RMS (mm)", np.round(np.sqrt((r[valid] ** 2).mean(0)) * 1e3, 2),
      "| flight frame (along, across, normal)", np.round(np.sqrt((rf[ok] ** 2).mean(0)) * 1e3, 2))
for g in np.unique(rec):
    m = valid & (rec == g)[:, None]
    per = np.sqrt(d2.sum(1) / np.maximum(valid.sum(1), 1))[rec == g] * 1e3
    print(f"  {g:24s} n {int((rec == g).sum()):2d} RMS {rms(m):.2f} mm, per throw median {np.median(per):.2f}, "
          f"per axis {np.round(np.sqrt((r[m]**2).mean(0))*1e3, 2)}, before/after first impact "
          f"{rms(m & (segm == 0)):.2f} / {rms(m & (segm >= 1)):.2f}")
for deg in (0, 1, 2, 3, 5):
    left = r.copy()
    for i in range(len(tid)):
        for s in np.unique(segm[i][valid[i]]):
            m = valid[i] & (segm[i] == s)
            if m.sum() <= deg + 2:
                continue
            tt = t_s[i, m]; tt = (tt - tt.mean()) / max(tt.std(), 1e-3)
            A = tt[:, None] ** np.arange(deg + 1)
            c, *_ = np.linalg.lstsq(A, r[i, m], rcond=None)
            left[i, m] = r[i, m] - A @ c
    print(f"after a degree-{deg} polynomial per segment and axis: RMS {np.sqrt((left[valid]**2).sum(-1).mean())*1e3:.2f} mm, "
          f"per axis {np.round(np.sqrt((left[valid]**2).mean(0))*1e3, 2)}; before/after first impact "
          f"{np.sqrt((left[valid & (segm == 0)]**2).sum(-1).mean())*1e3:.2f} / {np.sqrt((left[valid & (segm >= 1)]**2).sum(-1).mean())*1e3:.2f}")
for k in (1, 2, 5, 10, 20, 40):
    a, b = r[:, :-k], r[:, k:]
    m = valid[:, :-k] & valid[:, k:] & (segm[:, :-k] == segm[:, k:])
    print(f"lag {k:2d} autocorrelation per axis", np.round([np.corrcoef(a[m][:, j], b[m][:, j])[0, 1] for j in range(3)], 2))
# Common part: the mean residual of a recording's throws at the same time since the first detection (10 ms bins)
bins = np.floor(t / 0.01).astype(int)
for g in np.unique(rec):
    sel = (rec == g)
    m = valid & sel[:, None]
    tot = (r[m] ** 2).sum()
    mean = np.zeros((bins[m].max() + 1, 3)); cnt = np.zeros(bins[m].max() + 1)
    np.add.at(mean, bins[m], r[m]); np.add.at(cnt, bins[m], 1)
    mean /= np.maximum(cnt, 1)[:, None]
    common = (mean[bins[m]] ** 2).sum()
    print(f"  {g:24s} common over its throws at the same time: {common / tot:.0%} of the residual power; "
          f"mean curve (mm, every 0.1 s) z: {np.round(mean[::10, 2]*1e3, 1).tolist()}")
