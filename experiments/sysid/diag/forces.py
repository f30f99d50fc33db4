"""Model-free look at the aerodynamic force on the MPI throws: sliding quadratic fits of the
measured positions (25 inliers, ~140 ms, never across a detected impact) give v and a at the
window centre; a + g z is the air's acceleration: its part against v is drag (an effective
Kd = -a.e_v / |v|^2, 1/m), its part normal to v is lift (components on the horizontal axis across
v and on the normal e_n = e_v x e_across), shown per recording, binned by time since the first
detection (medians over throws). No model fit is used."""
import csv, pickle
import numpy as np

d = pickle.load(open("runs/diag/final.pkl", "rb"))
rec = np.array([m["recording"] for m in csv.DictReader(open("data/real/mpi_launcher_meta.csv"))])
t, pos, inl = d["t"], d["pos"].astype(np.float64), d["inlier"]
G, W = 9.81, 25
n = len(t)
rows = []
for i in range(n):
    m = inl[i]
    ti, p = t[i][m], pos[i][m]
    imp = np.sort(d["impact_t"][i][np.isfinite(d["impact_t"][i])])
    segid = np.searchsorted(imp, ti)
    for c in range(W // 2, len(ti) - W // 2):
        sl = slice(c - W // 2, c + W // 2 + 1)
        if segid[sl].min() != segid[sl].max():
            continue
        tt = ti[sl] - ti[c]
        X = np.stack([np.ones_like(tt), tt, 0.5 * tt ** 2], 1)
        coef, *_ = np.linalg.lstsq(X, p[sl], rcond=None)
        v, a = coef[1], coef[2]
        aero = a + np.array([0, 0, G])
        sp = np.linalg.norm(v)
        e1 = v / sp
        e2 = np.cross([0, 0, 1.0], e1); e2 /= np.linalg.norm(e2)
        e3 = np.cross(e1, e2)
        rows.append((i, ti[c], segid[c], sp, -aero @ e1 / sp ** 2, aero @ e2, aero @ e3, e1[2]))
R = np.array(rows)
out = {}
for g in np.unique(rec):
    ids = np.flatnonzero(rec == g)
    sel = np.isin(R[:, 0], ids)
    print(f"\n{g} ({len(ids)} throws): time bin, speed m/s, Kd_eff 1/m, lift across / normal m/s^2, "
          f"lift normal / |v|^2 1/m, segment (0 = before the first impact)  [medians; Kd of the fit {d['shared'][0]:.3f}]")
    for b0 in np.arange(0.0, 0.95, 0.05):
        s = sel & (R[:, 1] >= b0) & (R[:, 1] < b0 + 0.05)
        if s.sum() < 3 * len(ids) // 2:
            continue
        med = np.median(R[s], 0)
        q = np.percentile(R[s][:, 4], [25, 75])
        print(f"  {b0:4.2f}-{b0+0.05:4.2f}  {med[3]:5.2f}  {med[4]:6.3f} ({q[0]:.3f}..{q[1]:.3f})  {med[5]:6.2f} {med[6]:6.2f}  "
              f"{med[6] / med[3] ** 2:7.4f}  seg {int(med[2])}")
pickle.dump(R, open("runs/diag/forces.pkl", "wb"))
