"""Hypothesis 1, seam / knuckle force: is the final residual of the MPI throws an oscillation, at
what frequency, and does that follow the fitted |spin| (a seam force turns with the ball: 1x or 2x
its rotation rate)? Reads runs/diag/final.pkl (final_fit.py). Seconds, numpy only.

Per throw, the residual is projected off a nuisance span that is more generous than the model's
own per-throw freedom (position and velocity free in every flight segment between table bounces,
each axis), and so are the regressors (Frisch-Waugh). Then a sinusoid of free amplitude and phase
in each axis, a(t) = A cos(2 pi f t) + B sin(2 pi f t), is fitted for every f on a grid: E(f) is the
fraction of the projected residual it explains. White noise at the MPI sampling gives the null.
"""
import csv, os, pickle, sys
import numpy as np

d = pickle.load(open("runs/diag/final.pkl", "rb"))
rec = np.array([m["recording"] for m in csv.DictReader(open("data/real/mpi_launcher_meta.csv"))])
res, t, inl, local = d["res"].astype(np.float64), d["t"], d["inlier"], d["local"]
floor = d["floor"]
spin = np.linalg.norm(local[:, 6:9], axis=1)
n = len(t)
freqs = np.linspace(1.0, 40.0, 391)


def nuisance(ti, imp):
    cuts = np.concatenate([[-np.inf], np.sort(imp), [np.inf]])
    cols = []
    for a, b in zip(cuts[:-1], cuts[1:]):
        s = (ti >= a) & (ti < b)
        if s.sum() == 0:
            continue
        cols += [s * 1.0, s * (ti - ti[s].mean())]
    return np.stack(cols, 1)


def project(N, x):
    q, _ = np.linalg.qr(N)
    return x - q @ (q.T @ x)


def scan(ti, r, imp):
    """E(f) for one throw: r (L, 3) residual at times ti."""
    N = nuisance(ti, imp)
    rp = project(N, r)
    tot = np.sum(rp ** 2)
    out = np.zeros(len(freqs))
    for k, f in enumerate(freqs):
        X = project(N, np.stack([np.cos(2 * np.pi * f * ti), np.sin(2 * np.pi * f * ti)], 1))
        beta, *_ = np.linalg.lstsq(X, rp, rcond=None)
        out[k] = 1.0 - np.sum((rp - X @ beta) ** 2) / tot
    return out, np.sqrt(tot / len(ti))


rng = np.random.default_rng(0)
E = np.zeros((n, len(freqs)))
E0 = np.zeros((n, len(freqs)))
rms_proj = np.zeros(n)
rms_raw = np.zeros(n)
for i in range(n):
    m = inl[i]
    ti, r = t[i][m], res[i][m]
    imp = d["impact_t"][i][np.isfinite(d["impact_t"][i]) & d["impact_table"][i]]
    E[i], rms_proj[i] = scan(ti, r, imp)
    E0[i], _ = scan(ti, rng.normal(0, floor / np.sqrt(3), r.shape), imp)
    rms_raw[i] = np.sqrt(np.mean(np.sum(r ** 2, 1)))

best = freqs[np.argmax(E, 1)]
Ebest = E.max(1)
f1 = spin / (2 * np.pi)
near = lambda f0, tol=0.15: np.abs(best - f0) <= tol * np.maximum(f0, 1.0)
print(f"noise floor {floor*1e3:.2f} mm; per-throw residual RMS pooled {np.sqrt(np.mean(rms_raw**2))*1e3:.2f} mm, "
      f"after the per-segment position+velocity projection {np.sqrt(np.mean(rms_proj**2))*1e3:.2f} mm")
print("recording                 n  |w| rad/s  f_w Hz  best f (median, IQR)   E(best) median  E at f_w  E at 2f_w  null E(best)")
for g in np.unique(rec):
    s = rec == g
    Ew = np.array([np.interp(f1[i], freqs, E[i]) for i in np.flatnonzero(s)])
    E2w = np.array([np.interp(2 * f1[i], freqs, E[i]) for i in np.flatnonzero(s)])
    print(f"{g:<24} {s.sum():3d}  {np.median(spin[s]):8.1f}  {np.median(f1[s]):6.2f}  "
          f"{np.median(best[s]):5.1f} ({np.percentile(best[s],25):.1f}-{np.percentile(best[s],75):.1f})"
          f"       {np.median(Ebest[s]):.2f}          {np.median(Ew):.2f}      {np.median(E2w):.2f}      "
          f"{np.median(E0[s].max(1)):.2f}")
print(f"best f within 15% of |w|/2pi: {near(f1).sum()} / {n}, of 2|w|/2pi: {near(2*f1).sum()} / {n}")
# Chance rate of 'near': with best f drawn from the pooled best-f distribution of other throws.
perm = np.mean([np.sum(np.abs(rng.permutation(best) - f1) <= 0.15 * np.maximum(f1, 1.0)) for _ in range(200)])
perm2 = np.mean([np.sum(np.abs(rng.permutation(best) - 2*f1) <= 0.15 * np.maximum(2*f1, 1.0)) for _ in range(200)])
print(f"  by chance (best f permuted over throws): {perm:.1f} and {perm2:.1f}")
rank = lambda x: np.argsort(np.argsort(x)).astype(float)
print(f"rank correlation of best f with |w|: {np.corrcoef(rank(best), rank(spin))[0,1]:.2f}")
print("pooled mean E(f) (no-spin sessions | spinning sessions | null):")
ns = np.isin(rec, ["no_spin_robot_simple", "mn5008_no_spin"])
for f in (1, 2, 3, 4, 5, 6, 8, 10, 15, 20, 30, 40):
    k = np.argmin(np.abs(freqs - f))
    print(f"  {f:4.0f} Hz  {E[ns, k].mean():.3f}  {E[~ns, k].mean():.3f}  {E0[:, k].mean():.3f}")
# A sinusoid free per throw at its best f: 6 numbers + f per throw; what would it leave?
left = rms_proj * np.sqrt(1 - Ebest)
print(f"projected RMS left after each throw's best sinusoid: pooled {np.sqrt(np.mean(left**2))*1e3:.2f} mm "
      f"(from {np.sqrt(np.mean(rms_proj**2))*1e3:.2f}); no-spin {np.sqrt(np.mean(left[ns]**2))*1e3:.2f} mm")
pickle.dump({"E": E, "E0": E0, "freqs": freqs, "best": best, "spin": spin, "rec": rec}, open("runs/diag/seam.pkl", "wb"))
