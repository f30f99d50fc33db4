"""Hypotheses 2 and 3 against the final MPI residual, linearised at the final fit (A on all 88
throws, runs/diag/final.pkl from final_fit.py).

For each candidate, the columns it adds to the model (the derivative of the predicted positions
with respect to its coefficients, through the same ttjax.ball rollout for force terms) and the
residual are both projected, throw by throw, off the span of that throw's own fitted quantities
(initial position, velocity, spin: the exact Jacobian), so what a refit of each throw's own state
would absorb is taken out (Frisch-Waugh). Shared coefficients are then fitted by least squares
on training throws and scored on held-out throws: 4 random folds, and leave-one-recording-out
(each of the 4 launcher settings predicted from the other 3: does it carry over to other throws?).
Per-throw candidates (marked per-throw) are fitted throw by throw: in-sample only.

Sensing (H2): measured = p + M v (stereo cameras out of sync / rolling shutter, shared 3x3 M),
measured = p + D(p) with D a polynomial of degree 1..3 of the position (calibration distortion).
Flight (H3): drag coefficient rising with speed (a = -c |v|^2 v), Magnus lift saturating with
the spin ratio (a = -c |w| (w x v)/|v|), lift growing with speed, drag growing with spin, spin
decay growing with speed; and a non-spinning ball's seam force fixed in the flight frame
(a = |v|^2 (c2 e_across + c3 e_normal), per throw).
"""
import csv, os, pickle, sys, time
sys.path.insert(0, os.path.dirname(__file__))
import numpy as np
import jax
import jax.numpy as jnp
from _common import ACCEPTED as A, mpi_problem
from ttjax import ball
from ttjax.ball.terms import safe_norm
from ttjax.sysid import effects as E

t0 = time.time()
d = pickle.load(open("runs/diag/final.pkl", "rb"))
traj, seg, cfg, pb = mpi_problem()
rec = np.array([m["recording"] for m in csv.DictReader(open("data/real/mpi_launcher_meta.csv"))])
n = traj.n_trajectories
shared, local = jnp.asarray(d["shared"]), jnp.asarray(d["local"])


def x_(p, k):
    return p.extra.get(k, jnp.zeros(()))


def vrel(p, s):
    return s.vel - p.wind_mps


TERMS = {
    "dg_kd": lambda p, s: (-x_(p, "dg_kd") * safe_norm(vrel(p, s), keepdims=True) * vrel(p, s), jnp.zeros(3)),
    "dg_cd_speed": lambda p, s: (-x_(p, "dg_cd_speed") * safe_norm(vrel(p, s), keepdims=True) ** 2 * vrel(p, s), jnp.zeros(3)),
    "dg_lift_sat": lambda p, s: (-x_(p, "dg_lift_sat") * safe_norm(s.spin, keepdims=True) * jnp.cross(s.spin, vrel(p, s))
                                 / safe_norm(vrel(p, s), keepdims=True), jnp.zeros(3)),
    "dg_lift_speed": lambda p, s: (x_(p, "dg_lift_speed") * safe_norm(vrel(p, s), keepdims=True) * jnp.cross(s.spin, vrel(p, s)),
                                   jnp.zeros(3)),
    "dg_drag_spin": lambda p, s: (-x_(p, "dg_drag_spin") * safe_norm(s.spin, keepdims=True) * vrel(p, s), jnp.zeros(3)),
    "dg_decay_speed": lambda p, s: (jnp.zeros(3), -x_(p, "dg_decay_speed") * safe_norm(vrel(p, s), keepdims=True) * s.spin),
}


def _frame_terms(p, s):
    v = vrel(p, s)
    e1 = v / safe_norm(v, keepdims=True)
    e2 = jnp.cross(jnp.array([0.0, 0.0, 1.0]), e1)
    e2 = e2 / safe_norm(e2, keepdims=True)
    e3 = jnp.cross(e1, e2)
    sp2 = jnp.sum(v * v)
    return sp2 * (x_(p, "dg_seam_across") * e2 + x_(p, "dg_seam_normal") * e3), jnp.zeros(3)


TERMS["dg_seam"] = _frame_terms
for name, fn in TERMS.items():
    ball.register_flight_term(name, fn, replace=True)
EXT = ("dg_kd", "dg_cd_speed", "dg_lift_sat", "dg_lift_speed", "dg_drag_spin", "dg_decay_speed", "dg_seam_across", "dg_seam_normal")
spec = pb.spec
spec2 = E.ModelSpec(spec.model.replace(flight_terms=spec.model.flight_terms + tuple(TERMS)), spec.n_steps, spec.dt_s)


def predict(local_i, ext, t_i):
    fixed2 = pb.fixed.replace(extra={**pb.fixed.extra, **{k: ext[j] for j, k in enumerate(EXT)}})
    return E.make_predict(spec2, fixed2)(shared, local_i, t_i)[0]


def one(local_i, t_i):
    ext0 = jnp.zeros(len(EXT))
    pos = predict(local_i, ext0, t_i)
    j_loc = jax.jacfwd(predict, argnums=0)(local_i, ext0, t_i)       # (L, 3, p)
    j_ext = jax.jacfwd(predict, argnums=1)(local_i, ext0, t_i)       # (L, 3, e)
    vel = jax.jvp(lambda tt: predict(local_i, ext0, tt), (t_i,), (jnp.ones_like(t_i),))[1]
    return pos, j_loc, j_ext, vel


CACHE = "runs/diag/linear_tests_jac.npz"     # delete it after re-running final_fit.py
if os.path.exists(CACHE):
    pos, j_loc, j_ext, vel = [np.load(CACHE)[k] for k in ("pos", "j_loc", "j_ext", "vel")]
else:
    f = jax.jit(jax.vmap(one))
    outs = [f(local[i:i + 8], pb.data["t_s"][i:i + 8]) for i in range(0, n, 8)]
    pos, j_loc, j_ext, vel = [np.concatenate([np.asarray(o[k]) for o in outs]).astype(np.float64) for k in range(4)]
    np.savez(CACHE, pos=pos, j_loc=j_loc, j_ext=j_ext, vel=vel)
print(f"jacobians {time.time() - t0:.0f} s")
meas = np.asarray(traj.pos_m)
r = pos - meas
m = seg.inlier
print(f"check: residual RMS {np.sqrt(np.mean(np.sum(r[m] ** 2, 1))) * 1e3:.2f} mm "
      f"(final.pkl {np.sqrt(np.mean(np.sum(d['res'][m].astype(float) ** 2, 1))) * 1e3:.2f})")

# Columns (L, 3, k) per candidate; sign does not matter (least squares).
centre = np.array([np.median(meas[..., k][m]) for k in range(3)])
half = np.array([np.percentile(np.abs(meas[..., k][m] - centre[k]), 95) for k in range(3)])
u = (pos - centre) / half                      # scaled coordinates, about [-1, 1]


def mono(deg):
    out = []
    for a in range(deg + 1):
        for b in range(deg + 1 - a):
            for c in range(deg + 1 - a - b):
                if 0 < a + b + c <= deg:
                    out.append(u[..., 0] ** a * u[..., 1] ** b * u[..., 2] ** c)
    return np.stack(out, -1)                  # (N, L, q)


def per_axis(s):                                 # (N, L, q) scalars -> (N, L, 3, 3q) columns
    N, L, q = s.shape
    out = np.zeros((N, L, 3, 3 * q))
    for k in range(3):
        out[:, :, k, k * q:(k + 1) * q] = s
    return out


def ext(*names):
    return j_ext[..., [EXT.index(k) for k in names]]


cands = {
    "sensing: M v (3x3, shared)": per_axis(vel),
    "sensing: latency, p + dt v (1, shared)": vel[..., None],
    "sensing: distortion deg 1 (9, shared)": per_axis(mono(1)),
    "sensing: distortion deg 2 (27, shared)": per_axis(mono(2)),
    "sensing: distortion deg 3 (57, shared)": per_axis(mono(3)),
    "sensing: M v + distortion deg 2 (36)": np.concatenate([per_axis(vel), per_axis(mono(2))], -1),
    "flight: drag coefficient Kd (1; the library's drag_coefficient)": ext("dg_kd"),
    "flight: Cd rising with speed (1)": ext("dg_cd_speed"),
    "flight: Kd + Cd rising with speed (2)": ext("dg_kd", "dg_cd_speed"),
    "flight: Kd + drag growing with spin, Cd(S) (2)": ext("dg_kd", "dg_drag_spin"),
    "flight: Kd + Cd(S) + lift saturating (3)": ext("dg_kd", "dg_drag_spin", "dg_lift_sat"),
    "flight: Kd + Cd(S) + Cd(speed) (3)": ext("dg_kd", "dg_drag_spin", "dg_cd_speed"),
    "flight: lift saturating with spin ratio (1)": ext("dg_lift_sat"),
    "flight: lift growing with speed (1)": ext("dg_lift_speed"),
    "flight: drag growing with spin (1)": ext("dg_drag_spin"),
    "flight: spin decay growing with speed (1)": ext("dg_decay_speed"),
    "flight: Kd and all five above (6)": ext("dg_kd", "dg_cd_speed", "dg_lift_sat", "dg_lift_speed", "dg_drag_spin", "dg_decay_speed"),
}
per_throw = {
    "seam force fixed in the flight frame (2 per throw)": ext("dg_seam_across", "dg_seam_normal"),
    "M v per throw (9 per throw)": per_axis(vel),
    "distortion deg 2 per throw (27 per throw)": per_axis(mono(2)),
}

# Per-throw projection off the own-quantity Jacobian.
R, Q = [], []
for i in range(n):
    mi = m[i]
    J = j_loc[i][mi].reshape(-1, j_loc.shape[-1])
    q, _ = np.linalg.qr(J)
    Q.append(q)
    ri = r[i][mi].reshape(-1)
    R.append(ri - q @ (q.T @ ri))
cnt = m.sum(1)
tot = np.array([np.sum(x ** 2) for x in R])
print(f"residual off the own-quantity span: {np.sqrt(tot.sum() / cnt.sum()) * 1e3:.2f} mm")


def proj(i, X):
    Xi = X[i][m[i]].reshape(-1, X.shape[-1])
    return Xi - Q[i] @ (Q[i].T @ Xi)


def score(X, folds):
    Xp = [proj(i, X) for i in range(n)]
    sse = np.zeros(n)
    for k in np.unique(folds):
        tr = np.flatnonzero(folds != k)
        G = sum(Xp[i].T @ Xp[i] for i in tr)
        b = sum(Xp[i].T @ R[i] for i in tr)
        beta = np.linalg.solve(G + 1e-12 * np.trace(G) * np.eye(len(G)) / len(G), b)
        for i in np.flatnonzero(folds == k):
            sse[i] = np.sum((R[i] - Xp[i] @ beta) ** 2)
    return sse


folds_rand = pb.folds
folds_rec = np.unique(rec, return_inverse=True)[1]
base = np.sqrt(tot.sum() / cnt.sum()) * 1e3
ns = np.isin(rec, ["no_spin_robot_simple", "mn5008_no_spin"])
print(f"\n{'candidate':<58} in-sample  4-fold  leave-recording-out  (mm; no-spin throws 4-fold)")
for name, X in cands.items():
    Xp = [proj(i, X) for i in range(n)]
    G = sum(x.T @ x for x in Xp); b = sum(x.T @ y for x, y in zip(Xp, R))
    beta = np.linalg.solve(G + 1e-12 * np.trace(G) * np.eye(len(G)) / len(G), b)
    s_in = np.array([np.sum((R[i] - Xp[i] @ beta) ** 2) for i in range(n)])
    s_cv = score(X, folds_rand)
    s_rec = score(X, folds_rec)
    if name.startswith("flight"):
        print("      coefficients", np.round(beta, 5).tolist())
    rm = lambda s, sel=slice(None): np.sqrt(s[sel].sum() / cnt[sel].sum()) * 1e3
    print(f"{name:<58} {rm(s_in):6.2f}  {rm(s_cv):6.2f}  {rm(s_rec):8.2f}        ({rm(s_cv, ns):.2f} vs {rm(tot, ns):.2f})")
print(f"{'(none)':<58} {base:6.2f}")
print("\nper-throw candidates, in-sample (each throw its own coefficients):")
for name, X in per_throw.items():
    s = np.zeros(n)
    for i in range(n):
        Xi = proj(i, X)
        beta, *_ = np.linalg.lstsq(Xi, R[i], rcond=None)
        s[i] = np.sum((R[i] - Xi @ beta) ** 2)
    print(f"  {name:<52} pooled {np.sqrt(s.sum() / cnt.sum()) * 1e3:.2f} mm, no-spin {np.sqrt(s[ns].sum() / cnt[ns].sum()) * 1e3:.2f} mm")
print(f"done {time.time() - t0:.0f} s")
