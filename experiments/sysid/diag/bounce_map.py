"""Model-free bounce map of the MPI throws (session of 2026-12-17): per throw, the flight before
its first table bounce (t > 0.1 s) and the flight after it are fitted separately, each with its own
state at the bounce time, quadratic drag Kd and lift vector L (a = -g z - Kd |v| v + L x v; for
Magnus L = k_M w), by RK4 at 2 ms and Levenberg-Marquardt (scipy), no ttjax.ball model or shared
parameter. Printed per recording (medians): the restitution e = -v_z'/v_z, the tangential velocity
change dv_y (the throws fly along -y in the world frame), the lift change dL_x, and the k_M that a
rigid shell's spin-up would need, k_M = dL_x k r / dv_y (k = 2/3, r = 20 mm). Run from the repo
root; 60 s."""
import csv, os
os.environ.setdefault("JAX_PLATFORMS", "cpu")
import numpy as np, jax, jax.numpy as jnp
jax.config.update("jax_enable_x64", True)
from scipy.optimize import least_squares
from ttjax.sysid import io, segment, frame

G, H, NS = 9.81, 0.002, 300
K_SHELL, R = 2 / 3, 0.02
traj = io.load_csv("data/real/mpi_launcher.csv")
seg = segment.segment(traj)
traj, seg, _ = frame.to_world(traj, seg)
rec = np.array([m["recording"] for m in csv.DictReader(open("data/real/mpi_launcher_meta.csv"))])


def acc(x, v):
    return jnp.array([0, 0, -G]) - x[9] * jnp.linalg.norm(v) * v + jnp.cross(x[6:9], v)


def sim(x, t, back):
    """Positions at times t (s from the bounce; < 0 when back) from the state x[:6] at the bounce."""
    h = -H if back else H

    def step(c, _):
        p, v = c
        a1 = acc(x, v); a2 = acc(x, v + 0.5 * h * a1); a3 = acc(x, v + 0.5 * h * a2); a4 = acc(x, v + h * a3)
        return (p + h * (v + h / 6 * (a1 + a2 + a3)), v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)), (p, v)

    _, (P, V) = jax.lax.scan(step, (x[0:3], x[3:6]), jnp.arange(NS))
    k = jnp.clip(jnp.floor(jnp.abs(t) / H).astype(int), 0, NS - 1)
    return P[k] + V[k] * ((jnp.abs(t) - k * H) * (-1 if back else 1))[:, None]


res = {b: jax.jit(lambda x, t, p, b=b: (sim(x, t, b) - p).ravel()) for b in (True, False)}
jac = {b: jax.jit(jax.jacfwd(lambda x, t, p, b=b: (sim(x, t, b) - p).ravel())) for b in (True, False)}


def fit_flight(tt, pp, back):
    """One side's flight x = (pos (3), vel (3) at the bounce, L (3), Kd) fitted to positions pp at
    times tt (s from the bounce), from a parabola's state, by Levenberg-Marquardt."""
    c, *_ = np.linalg.lstsq(np.vander(tt, 3), pp, rcond=None)
    return least_squares(lambda x: np.asarray(res[back](x, tt, pp)), np.r_[c[2], c[1], np.zeros(3), 0.1],
                         jac=lambda x: np.asarray(jac[back](x, tt, pp)), method="lm").x


def bounce_sides(traj, seg, i, t_min_s, n_before, n_after):
    """Trajectory i's first table bounce: (its time (s), inlier mask, (before, after) masks over the
    inliers: t > t_min_s and 4 ms clear of the bounce), or None without a bounce or with fewer than
    n_before / n_after points on a side."""
    table = np.isfinite(seg.impact_t_s[i]) & seg.impact_is_table[i]
    if not table.any():
        return None
    k0 = np.flatnonzero(table)[0]
    tb = seg.impact_t_s[i][k0]
    m = seg.inlier[i] & traj.valid[i]
    t, sg = traj.t_s[i][m], seg.segment[i][m]
    sides = ((sg == k0) & (t > t_min_s) & (t < tb - 0.004), (sg == k0 + 1) & (t > tb + 0.004))
    if sides[0].sum() < n_before or sides[1].sum() < n_after:
        return None
    return tb, m, sides


def flight_pairs(t_min_s=0.1, n_before=25, n_after=15):
    """Per throw with a first table bounce: (recording, throw index, bounce time (s), fit before, fit
    after); a fit is x = (pos at the bounce (3, m), vel at the bounce (3, m/s), L (3, 1/s), Kd (1/m)).
    The flight before uses the points at t > t_min_s; throws with fewer than n_before / n_after points
    on a side, or a lift |L| > 2 1/s (a short flight fitted badly), are left out."""
    pairs = []
    for i in range(traj.n_trajectories):
        found = bounce_sides(traj, seg, i, t_min_s, n_before, n_after)
        if found is None:
            continue
        tb, m, sides = found
        t, p = traj.t_s[i][m], traj.pos_m[i][m]
        a, b = (fit_flight(t[sel] - tb, p[sel], back) for sel, back in zip(sides, (True, False)))
        if max(np.abs(a[6:9]).max(), np.abs(b[6:9]).max()) > 2:
            continue
        pairs.append((rec[i], i, tb, a, b))
    return pairs


if __name__ == "__main__":
    out = {}
    for g, i, tb, a, b in flight_pairs():
        dv, dl = b[3:6] - a[3:6], b[6:9] - a[6:9]
        out.setdefault(g, []).append((dl[0] * K_SHELL * R / dv[1], -b[5] / a[5], dv[1], -0.4 * (a[4] + R * a[6] / 0.0036),
                                      dl[0], a[6], b[6], a[4], a[5], a[9], b[9]))
    print("recording n | k_M for a rigid spin-up | e | dv_y | rolling cap 0.4|u| (k_M 0.0036) | dL_x | L_x before, after | "
          "v_y, v_z before | Kd before, after  (medians)")
    for g, v in out.items():
        v = np.array(v)
        print(f"{g:22s} {len(v):3d} " + " ".join(f"{x:.4g}" for x in np.median(v, 0)))
    # Is a throw's drag its own (one ball draggier than another, the ball_drag candidate)? Then the Kd
    # fitted before its bounce and the one fitted after it rise together over the throws of a setting.
    from scipy.stats import spearmanr
    for g, v in out.items():
        v = np.array(v)
        if len(v) >= 8:
            rho, p = spearmanr(v[:, -2], v[:, -1])
            print(f"{g:22s} Kd before vs after the bounce over throws: rank correlation {rho:+.2f} (p {p:.2g}); "
                  f"IQR before {np.subtract(*np.percentile(v[:, -2], [75, 25])):.3f}, after "
                  f"{np.subtract(*np.percentile(v[:, -1], [75, 25])):.3f} 1/m")
