"""The shape of the final MPI residual per throw (flight frame: along v, horizontal across v, the
normal n = v x across): plot of the worst no-spin throws (runs/diag/seam_shape.png) and, per
recording, how consistent the 1.5 Hz sinusoid of seam.py is over throws (phase, direction)."""
import csv, pickle
import numpy as np
import matplotlib
matplotlib.use("Agg")
import matplotlib.pyplot as plt

d = pickle.load(open("runs/diag/final.pkl", "rb"))
rec = np.array([m["recording"] for m in csv.DictReader(open("data/real/mpi_launcher_meta.csv"))])
res, t, inl, pos = d["res"].astype(np.float64), d["t"], d["inlier"], d["pos"]
pred = pos + res
n = len(t)


def frame(i):
    m = inl[i]
    ti, p = t[i][m], pred[i][m]
    v = np.gradient(p, ti, axis=0)
    e1 = v / np.linalg.norm(v, axis=1, keepdims=True)
    e2 = np.cross([0, 0, 1.0], e1); e2 /= np.linalg.norm(e2, axis=1, keepdims=True)
    e3 = np.cross(e1, e2)
    r = res[i][m]
    return ti, np.stack([np.sum(r * e1, 1), np.sum(r * e2, 1), np.sum(r * e3, 1)], 1), v


per = np.array([np.sqrt(np.mean(np.sum(res[i][inl[i]] ** 2, 1))) for i in range(n)])
fig, axes = plt.subplots(4, 3, figsize=(14, 11), sharex=True)
for row, g in enumerate(np.unique(rec)):
    ids = np.flatnonzero(rec == g)
    for k, lab in enumerate(("along v", "across (horizontal)", "normal (up-ish)")):
        ax = axes[row, k]
        for i in ids[np.argsort(-per[ids])][:6]:
            ti, rf, _ = frame(i)
            ax.plot(ti, -rf[:, k] * 1e3, lw=0.8)     # measured - predicted
            for ti_imp in d["impact_t"][i][np.isfinite(d["impact_t"][i])]:
                ax.axvline(ti_imp, color="grey", lw=0.3)
        ax.set_title(f"{g}: {lab}", fontsize=9)
        ax.set_ylabel("mm")
axes[-1, 1].set_xlabel("t (s)")
fig.tight_layout()
fig.savefig("runs/diag/seam_shape.png", dpi=80)

# Pooled mean residual over throws of one recording at the same time (the shared part).
for g in np.unique(rec):
    ids = np.flatnonzero(rec == g)
    bins = np.arange(0, 1.0, 0.05)
    acc = np.zeros((len(bins), 3)); cnt = np.zeros(len(bins)); sq = np.zeros(len(bins))
    for i in ids:
        ti, rf, _ = frame(i)
        b = np.digitize(ti, bins) - 1
        np.add.at(acc, b, rf); np.add.at(cnt, b, 1); np.add.at(sq, b, np.sum(rf ** 2, 1))
    mean = acc / np.maximum(cnt, 1)[:, None]
    common = np.sum(cnt * np.sum(mean ** 2, 1)) / np.sum(sq)
    print(f"{g:<22} share of residual power common to the recording's throws at the same time: {common:.2f}")
    print("   t(s)  " + " ".join(f"{b:5.2f}" for b in bins[::2]))
    for k, lab in enumerate(("along", "across", "normal")):
        print(f"   {lab:<6} " + " ".join(f"{mean[j, k]*1e3:5.1f}" for j in range(0, len(bins), 2)))
