"""Is the MPI bounce a law or a scatter? (session of 2026-12-23) Per throw, bounce_map.py's
model-free flights before and after the first table bounce (own state at the bounce, Kd, lift L per
side). A shared bounce law is a map from what comes in (v, L before) to what goes out (v, L after).
Within one launcher setting the throws come in nearly alike, so the spread of what goes out, set
against the spread the fits' own noise makes (their Gauss-Newton covariance at the measured noise),
says whether the bounce repeats: where it does not, no shared law carries every throw across it.
Also the least-squares affine map out = A in + b over the robot throws (in: v, L_x before), its
leave-one-out residual against the fit noise, and what a throw's v_out error does to the positions
after the bounce (an RMS over its post-bounce points). Run from the repo root; ~90 s."""
import os, sys
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
import bounce_map as bm

pairs = bm.flight_pairs()


def cov(tt, pp, x, back):
    """Gauss-Newton covariance of a side's fit x at its own residual RMS per coordinate."""
    J = np.asarray(bm.jac[back](x, tt, pp))
    r = np.asarray(bm.res[back](x, tt, pp))
    s2 = r @ r / max(len(r) - len(x), 1)
    return s2 * np.linalg.pinv(J.T @ J), np.sqrt(np.mean(r.reshape(-1, 3) ** 2) * 3)


rows = []
for g, i, tb, a, b in pairs:
    found = bm.bounce_sides(bm.traj, bm.seg, i, 0.1, 25, 15)
    _, m, sides = found
    t, p = bm.traj.t_s[i][m], bm.traj.pos_m[i][m]
    ca, ra = cov(t[sides[0]] - tb, p[sides[0]], a, True)
    cb, rb = cov(t[sides[1]] - tb, p[sides[1]], b, False)
    dur = (t[sides[1]] - tb).max()
    rows.append(dict(g=g, i=i, a=a, b=b, sa=np.sqrt(np.diag(ca)), sb=np.sqrt(np.diag(cb)), ra=ra, rb=rb, dur=dur))

names = ["px", "py", "pz", "vx", "vy", "vz", "Lx", "Ly", "Lz", "Kd"]
print("per recording: median of each quantity, its spread over throws (1.4826 MAD), and the fits' own sd (median)")
for g in sorted({r["g"] for r in rows}):
    R = [r for r in rows if r["g"] == g]
    if len(R) < 5:
        continue
    print(f"\n{g} ({len(R)} throws), post-bounce flight {np.median([r['dur'] for r in R]):.2f} s, "
          f"side RMS before {np.median([r['ra'] for r in R])*1e3:.2f} after {np.median([r['rb'] for r in R])*1e3:.2f} mm")
    for side in "ab":
        X = np.array([r[side] for r in R]); S = np.array([r["s" + side] for r in R])
        med = np.median(X, 0); mad = 1.4826 * np.median(np.abs(X - med), 0)
        print(f"  {'before' if side == 'a' else 'after '} " + " ".join(
            f"{n} {med[k]:+.3f}/{mad[k]:.3f}/{np.median(S[:, k]):.3f}" for k, n in enumerate(names) if k >= 3))
    # out against in: affine map of (v_out, L_out) on (v_in, L_in) over this recording, leave one out
    Xin = np.array([np.r_[r["a"][3:6], r["a"][6:9]] for r in R]); Yout = np.array([np.r_[r["b"][3:6], r["b"][6:9]] for r in R])
    Sout = np.array([np.r_[r["sb"][3:6], r["sb"][6:9]] for r in R])
    for cols, tag in (([0, 1, 2], "v_in"), ([0, 1, 2, 3], "v_in, L_x in")):
        if len(R) <= len(cols) + 4:
            continue
        D = np.c_[Xin[:, cols], np.ones(len(R))]
        loo = []
        for k in range(len(R)):
            keep = np.arange(len(R)) != k
            coef, *_ = np.linalg.lstsq(D[keep], Yout[keep], rcond=None)
            loo.append(Yout[k] - D[k] @ coef)
        loo = np.array(loo)
        rms = np.sqrt(np.mean(loo ** 2, 0)); own = np.sqrt(np.mean(Sout ** 2, 0))
        print(f"  affine map from {tag}: leave-one-out RMS of v_out x,y,z {rms[0]:.3f} {rms[1]:.3f} {rms[2]:.3f} m/s "
              f"(fit sd {own[0]:.3f} {own[1]:.3f} {own[2]:.3f}); L_out x,y,z {rms[3]:.3f} {rms[4]:.3f} {rms[5]:.3f} 1/s "
              f"(fit sd {own[3]:.3f} {own[4]:.3f} {own[5]:.3f})")
        # what that v_out error alone does to the post-bounce positions: |dv| t over the flight after
        T = np.median([r["dur"] for r in R])
        tt = np.linspace(0, T, 50)
        print(f"  a v_out error of that size, held over the {T:.2f} s after the bounce, is "
              f"{np.sqrt(np.mean(tt**2)) * np.sqrt(np.sum(rms[:3]**2 - np.minimum(own[:3]**2, rms[:3]**2)))*1e3:.1f} mm RMS there "
              f"(fit noise taken out)")

# A kick at the contact is a tangential impulse J (per unit mass): dv_t = -J and dw = n x (-J) ... the
# spin follows the velocity, dw_x = dv_y / (k r) and dw_y = -dv_x / (k r), so the lift after it moves
# by k_M dw. Over the throws of a setting, do the outgoing velocity's and lift's deviations move so?
from scipy.stats import spearmanr
for g in sorted({r["g"] for r in rows}):
    R = [r for r in rows if r["g"] == g]
    if len(R) < 8:
        continue
    B = np.array([r["b"] for r in R]); A_ = np.array([r["a"] for r in R])
    d = B - np.median(B, 0)
    for (vi, li, tag) in ((4, 6, "v_y out vs L_x out"), (3, 7, "v_x out vs L_y out"), (5, 6, "v_z out vs L_x out"),
                          (4, 5, "v_y out vs v_z out"), (4, 9, "v_y out vs Kd after")):
        rho, p = spearmanr(d[:, vi], d[:, li])
        slope = np.polyfit(d[:, vi], d[:, li], 1)[0]
        print(f"{g:22s} {tag}: rank correlation {rho:+.2f} (p {p:.2g}), slope {slope:+.3f}")
    # does the bounce drift over the recording (ball wear) or with where it lands?
    order = np.array([r["i"] for r in R])
    for k, tag in ((4, "v_y out"), (5, "v_z out"), (3, "v_x out")):
        for x, xt in ((order, "throw index"), (B[:, 0], "bounce x"), (B[:, 1], "bounce y"), (A_[:, 9], "Kd before")):
            rho, p = spearmanr(x, d[:, k])
            if p < 0.05:
                print(f"{g:22s} {tag} with {xt}: rank correlation {rho:+.2f} (p {p:.2g})")

# Where it lands: the affine map again with the bounce's place on the table (x, y) as inputs too (a
# table whose surface is not flat turns each bounce by its local slope), and with x, y, their squares
# and product
print()
for g in sorted({r["g"] for r in rows}):
    R = [r for r in rows if r["g"] == g]
    if len(R) < 8:
        continue
    Xin = np.array([r["a"][3:6] for r in R]); P = np.array([r["a"][0:2] for r in R])
    Yout = np.array([np.r_[r["b"][3:6], r["b"][6:9]] for r in R])
    print(g, "bounce place: x", np.round(np.percentile(P[:, 0], [0, 50, 100]), 3), "y", np.round(np.percentile(P[:, 1], [0, 50, 100]), 3))
    for tag, D in (("v_in", np.c_[Xin, np.ones(len(R))]), ("v_in + place", np.c_[Xin, P, np.ones(len(R))]),
                   ("place", np.c_[P, np.ones(len(R))]), ("place, quadratic", np.c_[P, P**2, P[:, :1]*P[:, 1:], np.ones(len(R))])):
        if len(R) <= D.shape[1] + 3:
            continue
        loo = []
        for k in range(len(R)):
            keep = np.arange(len(R)) != k
            coef, *_ = np.linalg.lstsq(D[keep], Yout[keep], rcond=None)
            loo.append(Yout[k] - D[k] @ coef)
        rms = np.sqrt(np.mean(np.array(loo) ** 2, 0))
        print(f"  out from {tag:18s}: LOO RMS v_out {rms[0]:.3f} {rms[1]:.3f} {rms[2]:.3f} m/s, L_out {rms[3]:.3f} {rms[4]:.3f} {rms[5]:.3f} 1/s")
    # the outgoing direction: angle of v_out in the (y, z) plane and of (x, z), against the place
    ang_yz = np.arctan2(Yout[:, 2], -Yout[:, 1]); ang_xz = np.arctan2(Yout[:, 0], Yout[:, 2])
    spd = np.linalg.norm(Yout[:, :3], axis=1)
    print(f"  outgoing speed {np.median(spd):.3f} spread {1.4826*np.median(np.abs(spd-np.median(spd))):.3f} m/s; "
          f"elevation spread {1.4826*np.median(np.abs(ang_yz-np.median(ang_yz)))*1e3:.1f} mrad, lateral {1.4826*np.median(np.abs(ang_xz-np.median(ang_xz)))*1e3:.1f} mrad")
    for a_, tag in ((ang_yz, "elevation"), (ang_xz, "lateral")):
        for x, xt in ((P[:, 0], "x"), (P[:, 1], "y")):
            rho, p = spearmanr(x, a_)
            print(f"    {tag} with bounce {xt}: rank {rho:+.2f} (p {p:.2g}), slope {np.polyfit(x, a_, 1)[0]*1e3:+.1f} mrad/m")
