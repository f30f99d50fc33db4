"""The racket's contact from recordings of play (`ttjax sysid-racket`): the paddle's normal restitution,
read at every racket hit from the ball's camera track on both sides of the hit and the paddle's motion,
which the joint log gives through the robot's kinematic chain.

`ttjax sysid` cuts each flight at its racket hits (it has no paddle to fly the ball against) and so never
sees the paddle; `paddle_restitution` stays the training default (0.73) however the real blade
rebounds. Here each hit is read as a collision on its own:

1. The paddle at the camera's times: the logged joints interpolated, the chain's paddle pose (centre,
   face normal = the rotation's z column) and its velocity (`ttjax.robot.model.chain_paddle_velocity`).
2. A hit: the detection nearest the blade's plane, within the disc (plus a margin), with the ball on the
   same face before and after it (a ball that passes the blade is no hit).
3. Each side's flight: a robust quadratic per axis over up to `window_frames` detections that end one
   frame short of the hit (false detections and a bounce inside the window drop out: a side that fits
   worse than `max_fit_noise` times the set's noise is shortened, then given up, and counted).
4. Contact: the time the incoming fit reaches the face (its centre one ball radius off the plane) and the
   time the outgoing fit leaves it, the blade moving with the logged joints meanwhile. The velocities
   relative to the blade's surface point under the ball, v_p + w_p x (c - p), are read there.
5. e = -u_out.n / u_in.n per hit; the set's e by least squares over the hits (u_in.n as the regressor),
   hits more than 3.5 robust sd off refused, a bootstrap 95 % interval, and a k-fold held-out error of
   the predicted outgoing normal speed against the prior's.

The tangential part (`paddle_friction`) is not fitted: it needs the ball's spin as it meets the blade,
which the short flight before the hit does not show; the report gives the tangential error as it is.
The written ball_model.json is the given ball model (or the training default) with paddle_restitution
replaced where enough hits agree, else unchanged, and says which.
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from pathlib import Path

import numpy as np

from ttjax.errors import InputError

MIN_HITS = 8                # fewer usable hits: the prior stays
WINDOW_FRAMES = 7           # detections per side (56 ms at 125 Hz)
MIN_FRAMES = 4              # a side shortened below this is given up
MAX_GAP_S = 0.03            # a side's first detection at most this far from the hit frame per frame in it
NEAR_PLANE_M = 0.10         # the hit frame: ball centre within this of the blade's plane ...
DISC_MARGIN_M = 0.05        # ... and within the disc's radius plus this of its axis
MAX_FIT_NOISE = 3.0         # a side whose fit rms is above this times the set's noise is shortened
TRIM_SD = 3.5               # hits this many robust sd off the fitted e are refused
CONTACT_GRID_S = 1e-4       # the contact time's resolution
MAX_CROSSING_DISAGREEMENT_S = 3e-3   # the outgoing fit may leave the face this much before the incoming meets it
BOOTSTRAP = 2000
FK_BUCKET = 64              # the paddle's kinematics run on rows padded to a multiple of this


@dataclasses.dataclass(frozen=True)
class Hit:
    """One racket hit read from a trajectory. Velocities relative to the blade's surface point (m/s, world
    frame); normal: the face's outward unit normal on the ball's side."""

    traj_id: str
    t_in_s: float
    t_out_s: float
    u_in: np.ndarray
    u_out: np.ndarray
    normal_in: np.ndarray
    normal_out: np.ndarray
    rms_in_m: float
    rms_out_m: float
    frames_in: int
    frames_out: int

    @property
    def approach_mps(self) -> float:
        return float(-self.u_in @ self.normal_in)

    @property
    def departure_mps(self) -> float:
        return float(self.u_out @ self.normal_out)


def _paddle_fn(chain):
    """jit'd (q (T, 8), qd (T, 8)) -> paddle centre (T, 3), rotation (T, 3, 3), velocity (T, 3), angular
    velocity (T, 3) through the plain-array chain."""
    import jax

    from ttjax.robot.model import chain_paddle_pose, chain_paddle_velocity

    def one(q, qd):
        pos, rot = chain_paddle_pose(chain, q)
        vel, ang = chain_paddle_velocity(chain, q, qd)
        return pos, rot, vel, ang

    f = jax.jit(jax.vmap(one))

    def call(q, qd):
        # Rows padded to a multiple of FK_BUCKET (the last one repeated): one compile serves every
        # trajectory's length and contact grid.
        n = len(q)
        pad = (-n) % FK_BUCKET
        q, qd = (np.concatenate([np.asarray(a, np.float32), np.repeat(np.asarray(a, np.float32)[-1:], pad, 0)])
                 for a in (q, qd))
        return tuple(np.asarray(x, np.float64)[:n] for x in f(q, qd))
    return call


def _interp(t, tj, x):
    """x (L, k) sampled at tj (L,), linearly at t (T,)."""
    return np.stack([np.interp(t, tj, x[:, a]) for a in range(x.shape[1])], axis=1)


def _quad_fit(t, p, t_ref, noise_m):
    """Robust per-axis quadratic p(t) = a + b s + c s^2 / 2, s = t - t_ref, through detections (t, p): points
    more than 4 x max(noise, rms) off are dropped, refitted. Returns (coef (3, 3): rows a, b, c; rms (m,
    per axis) of the kept points; kept count) or None."""
    keep = np.ones(len(t), bool)
    for _ in range(3):
        if keep.sum() < MIN_FRAMES:
            return None
        s = t[keep] - t_ref
        A = np.stack([np.ones_like(s), s, 0.5 * s * s], axis=1)
        coef, *_ = np.linalg.lstsq(A, p[keep], rcond=None)
        s_all = t - t_ref
        res = p - np.stack([np.ones_like(s_all), s_all, 0.5 * s_all * s_all], axis=1) @ coef
        d = np.linalg.norm(res, axis=1)
        dof = max(int(keep.sum()) - 3, 1)
        rms = float(np.sqrt(np.sum(res[keep] ** 2) / (3 * dof)))
        new = d < 4.0 * max(noise_m, rms) * math.sqrt(3.0)
        if np.array_equal(new, keep):
            break
        keep = new
    if keep.sum() < MIN_FRAMES:
        return None
    return coef, rms, int(keep.sum())


def _at(coef, t, t_ref):
    s = np.asarray(t - t_ref, np.float64)[..., None]
    return coef[0] + coef[1] * s + 0.5 * coef[2] * s * s, coef[1] + coef[2] * s


@dataclasses.dataclass(frozen=True)
class _Candidate:
    traj_id: str
    m: int                       # the hit frame
    side: float                  # +1: the ball on the +z face
    t: np.ndarray
    p: np.ndarray
    tj: np.ndarray
    q: np.ndarray
    qd: np.ndarray


def _candidates(traj, jlog, paddle, paddle_radius_m: float, why: Counter) -> list[_Candidate]:
    """Trajectories with a hit frame (step 2 of the module docstring)."""
    episodes = {e: k for k, e in enumerate(jlog.episode)}
    out = []
    for i, tid in enumerate(traj.traj_id):
        j = episodes.get(tid)
        if j is None:
            why["no joint log for the trajectory"] += 1
            continue
        ok = traj.valid[i]
        t = traj.t_s[i][ok] + traj.t0_s[i]
        p = traj.pos_m[i][ok].astype(np.float64)
        vj = jlog.valid[j]
        tj, q, qd = jlog.t_s[j][vj], jlog.q[j][vj], jlog.qd[j][vj]
        inside = (t >= tj[0]) & (t <= tj[-1])
        if inside.sum() < 2 * MIN_FRAMES + 1:
            why["too few detections while the joints were logged"] += 1
            continue
        t, p = t[inside], p[inside]
        c, rot, _, _ = paddle(_interp(t, tj, q), _interp(t, tj, qd))
        n = rot[:, :, 2]
        s = np.sum((p - c) * n, axis=1)
        rho = np.linalg.norm((p - c) - s[:, None] * n, axis=1)
        near = (np.abs(s) < NEAR_PLANE_M) & (rho < paddle_radius_m + DISC_MARGIN_M)
        if not near.any():
            why["no detection near the blade (no hit)"] += 1
            continue
        m = int(np.flatnonzero(near)[np.argmin(np.abs(s[near]))])
        before, after = s[max(0, m - 3):m], s[m + 1:m + 4]
        if len(before) == 0 or len(after) == 0:
            why["the hit at the track's end"] += 1
            continue
        side = float(np.sign(np.median(before)))
        if side == 0 or np.sign(np.median(after)) != side:
            why["the ball passes the blade's plane (no rebound)"] += 1
            continue
        out.append(_Candidate(tid, m, side, t, p, tj, q, qd))
    return out


def _sides(cand: _Candidate, noise_m: float, max_rms_m: float | None):
    """(incoming fit, outgoing fit, their windows' ends) of a candidate, each side shortened from the hit
    outward while its rms is above max_rms_m; None (with the reason) where a side cannot be fitted."""
    t, p, m = cand.t, cand.p, cand.m
    fits = []
    for direction in (-1, 1):
        idx = np.arange(m - 1, max(-1, m - 1 - WINDOW_FRAMES), -1) if direction < 0 else \
            np.arange(m + 1, min(len(t), m + 1 + WINDOW_FRAMES))
        idx = idx[np.abs(t[idx] - t[m]) <= MAX_GAP_S * np.arange(1, len(idx) + 1)]
        got = None
        while len(idx) >= MIN_FRAMES:
            sel = np.sort(idx)
            f = _quad_fit(t[sel], p[sel], t[m], noise_m)
            if f is not None and (max_rms_m is None or f[1] <= max_rms_m):
                got = (f, float(t[sel].min()), float(t[sel].max()))
                break
            idx = idx[:-1]          # the far end goes first (a bounce before the hit, the flight's curve)
        if got is None:
            return None, "incoming" if direction < 0 else "outgoing"
        fits.append(got)
    return fits, None


def _contact(cand: _Candidate, fits, paddle, ball_radius_m: float):
    """Step 4: the contact times and the relative velocities there, or None (with the reason)."""
    (f_in, _, t_in_end), (f_out, t_out_start, _) = fits
    t0, t1 = t_in_end, t_out_start
    grid = np.arange(t0, t1 + CONTACT_GRID_S, CONTACT_GRID_S)
    c, rot, v, w = paddle(_interp(grid, cand.tj, cand.q), _interp(grid, cand.tj, cand.qd))
    n = cand.side * rot[:, :, 2]
    x_in, v_in = _at(f_in[0], grid, cand.t[cand.m])
    x_out, v_out = _at(f_out[0], grid, cand.t[cand.m])
    gap_in = np.sum((x_in - c) * n, axis=1) - ball_radius_m
    gap_out = np.sum((x_out - c) * n, axis=1) - ball_radius_m
    touch = np.flatnonzero(gap_in <= 0)
    leave = np.flatnonzero(gap_out <= 0)
    if len(touch) == 0 or len(leave) == 0:
        return None, "the side fits do not reach the blade between the frames"
    a, b = int(touch[0]), int(leave[-1])
    # An instant collision has both crossings at one time; the fits' noise puts the departure a little
    # before the arrival as often as after it (a soft contact lasts ~1 ms).
    if (a - b) * CONTACT_GRID_S > MAX_CROSSING_DISAGREEMENT_S:
        return None, "the ball leaves the blade long before it meets it (the side fits disagree)"

    def rel(k, x, vel):
        contact = x[k] - ball_radius_m * n[k]
        surface = v[k] + np.cross(w[k], contact - c[k])
        return vel[k] - surface

    u_in, u_out = rel(a, x_in, v_in), rel(b, x_out, v_out)
    if u_in @ n[a] >= 0 or u_out @ n[b] <= 0:
        return None, "no approach before or no departure after the contact"
    return (float(grid[a]), float(grid[b]), u_in, u_out, n[a], n[b]), None


def read_hits(traj, jlog, chain, paddle_radius_m: float, ball_radius_m: float) -> tuple[list[Hit], dict, float]:
    """Every usable racket hit of the trajectories `traj` (ttjax.sysid.io.Trajectories) with the joint log
    `jlog` (ttjax.robot.joint_log.JointLog; episodes matched by label). Returns (hits, counts of the
    trajectories left out by reason, the set's noise per axis (m))."""
    paddle = _paddle_fn(chain)
    why: Counter = Counter()
    cands = _candidates(traj, jlog, paddle, paddle_radius_m, why)
    # The set's noise: the median rms of every side fitted without a bound (most windows hold clean flight).
    first = [_sides(c, 0.002, None) for c in cands]
    rms = [f[1] for fits, _ in first if fits for f, _, _ in fits]
    noise = float(np.median(rms)) if rms else 0.002
    hits = []
    for cand in cands:
        fits, bad = _sides(cand, noise, MAX_FIT_NOISE * noise)
        if fits is None:
            why[f"the {bad} flight fits worse than {MAX_FIT_NOISE:g}x the noise"] += 1
            continue
        got, bad = _contact(cand, fits, paddle, ball_radius_m)
        if got is None:
            why[bad] += 1
            continue
        t_a, t_b, u_in, u_out, n_a, n_b = got
        hits.append(Hit(cand.traj_id, t_a, t_b, u_in, u_out, n_a, n_b, fits[0][0][1], fits[1][0][1],
                        fits[0][0][2], fits[1][0][2]))
    return hits, dict(why), noise


def _ls_e(x, y):
    """e of y = e x (x = approach, y = departure speeds) by least squares through the origin."""
    return float(np.sum(x * y) / max(np.sum(x * x), 1e-30))


def fit_restitution(hits: list[Hit], prior: float, folds: int = 5, seed: int = 0) -> dict:
    """Step 5: the paddle's e from the hits, with its interval and held-out errors against the prior's."""
    x = np.array([h.approach_mps for h in hits])
    y = np.array([h.departure_mps for h in hits])
    keep = np.ones(len(x), bool)
    for _ in range(5):
        if keep.sum() < MIN_HITS:
            break
        e = _ls_e(x[keep], y[keep])
        r = y - e * x
        sd = 1.4826 * np.median(np.abs(r[keep] - np.median(r[keep]))) + 1e-9
        new = np.abs(r) <= TRIM_SD * sd
        if np.array_equal(new, keep):
            break
        keep = new
    n = int(keep.sum())
    out = {"hits": len(hits), "used": n, "refused": int(len(hits) - n), "prior": float(prior),
           "approach_mps": _quantiles(x), "departure_mps": _quantiles(y)}
    if n < MIN_HITS:
        out.update(identified=False, why=f"{n} usable hits, fewer than {MIN_HITS}: the prior stays", value=float(prior))
        return out
    xs, ys = x[keep], y[keep]
    e = _ls_e(xs, ys)
    if not 0.0 < e <= 1.0:
        # A restitution outside (0, 1] is no blade's: the reading failed (a wrong chain or time base).
        out.update(identified=False, why=f"the hits give e = {e:.3f}, outside (0, 1]: the prior stays", value=float(prior))
        return out
    rng = np.random.default_rng(seed)
    boot = np.array([_ls_e(xs[k], ys[k]) for k in rng.integers(0, n, (BOOTSTRAP, n))])
    fold = rng.permutation(n) % max(2, min(folds, n))
    pred = np.empty(n)
    for k in np.unique(fold):
        tr = fold != k
        pred[~tr] = _ls_e(xs[tr], ys[tr]) * xs[~tr]
    rms = lambda r: float(np.sqrt(np.mean(r ** 2)))  # noqa: E731
    out.update(identified=True, value=e, ci95=[float(np.quantile(boot, 0.025)), float(np.quantile(boot, 0.975))],
               per_hit_sd=float(np.std(ys / xs, ddof=1)),
               holdout_departure_rmse_mps={"prior": rms(ys - prior * xs), "fitted": rms(ys - pred)},
               folds=int(len(np.unique(fold))))
    return out


def _quantiles(v) -> dict:
    v = np.asarray(v, float)
    if len(v) == 0:
        return {}
    return {"min": float(v.min()), "median": float(np.median(v)), "max": float(v.max())}


def tangential_error(hits: list[Hit], restitution: float, friction: float, radius_m: float) -> float | None:
    """RMS (m/s) of the outgoing tangential velocity the impact model predicts (no incoming spin: it is not
    seen) against the measured, over the hits."""
    if not hits:
        return None
    from ttjax.ball.impacts import collide

    u_in = np.stack([h.u_in for h in hits])
    n = np.stack([h.normal_in for h in hits])
    u_out = np.stack([h.u_out for h in hits])
    vel, _ = collide(u_in, np.zeros_like(u_in), n, np.zeros_like(u_in), restitution, friction, radius_m)
    vel = np.asarray(vel, np.float64)
    d = (vel - u_out) - np.sum((vel - u_out) * n, axis=1, keepdims=True) * n
    return float(np.sqrt(np.mean(np.sum(d ** 2, axis=1))))


def identify(ball_csv, joints_csv, out_dir, *, ball_model: str | None = None, folds: int = 5, seed: int = 0,
             log=print) -> dict:
    """`ttjax sysid-racket`: the hits of the recordings, the fitted restitution, racket.json, racket_hits.png
    and ball_model.json (`ball_model`, or the training default, with paddle_restitution replaced where
    identified) in out_dir. Returns the report."""
    from ttjax.ball.io import load_model, save_model
    from ttjax.ball.params import isr_model
    from ttjax.robot.joint_log import read_joint_log
    from ttjax.robot.limits import default_limits
    from ttjax.runs import write_json
    from ttjax.sysid.io import read_detections

    traj, _ = read_detections(ball_csv)
    jlog = read_joint_log(joints_csv)
    model, params = load_model(ball_model) if ball_model else isr_model()
    lim = default_limits()
    hits, left_out, noise = read_hits(traj, jlog, lim.chain, float(lim.paddle_radius_m), float(params.radius_m))
    log(f"[sysid-racket] {len(hits)} racket hits read from {len(traj.traj_id)} trajectories (camera noise "
        f"{noise * 1e3:.2f} mm per axis); left out: " + (", ".join(f"{v} {k}" for k, v in sorted(left_out.items()))
                                                         or "none"))
    prior = float(params.paddle_restitution)
    e = fit_restitution(hits, prior, folds=folds, seed=seed)
    friction = float(params.paddle_friction)
    tang = {"prior": tangential_error(hits, prior, friction, float(params.radius_m)),
            "fitted": tangential_error(hits, e["value"], friction, float(params.radius_m))}
    report = {
        "ball_csv": str(ball_csv), "joints_csv": str(joints_csv), "ball_model": ball_model or "isr (training default)",
        "trajectories": len(traj.traj_id), "left_out": left_out, "camera_noise_m": noise,
        "paddle_restitution": e,
        "paddle_friction": {"value": friction, "identified": False,
                            "why": "the ball's spin as it meets the blade is not seen in the short flight before the "
                                   "hit; the prior stays",
                            "tangential_rmse_mps_no_incoming_spin": tang},
        "hits": [{"traj_id": h.traj_id, "t_in_s": h.t_in_s, "t_out_s": h.t_out_s, "approach_mps": h.approach_mps,
                  "departure_mps": h.departure_mps, "rms_in_m": h.rms_in_m, "rms_out_m": h.rms_out_m,
                  "frames": [h.frames_in, h.frames_out]} for h in hits],
    }
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    new = params.replace(paddle_restitution=np.float32(e["value"])) if e["identified"] else params
    src = (f"ttjax sysid-racket on {Path(ball_csv).name} + {Path(joints_csv).name}: paddle_restitution "
           + (f"{e['value']:.3f} (95 % {e['ci95'][0]:.3f}-{e['ci95'][1]:.3f}, {e['used']} hits)" if e["identified"]
              else f"{prior:.3f} kept ({e['why']})") + f"; the rest from {ball_model or 'the isr preset'}")
    save_model(out_dir / "ball_model.json", model, new, source=src)
    report["written_ball_model"] = str(out_dir / "ball_model.json")
    write_json(out_dir / "racket.json", report)
    figure(hits, e, out_dir / "racket_hits.png")
    if e["identified"]:
        h = e["holdout_departure_rmse_mps"]
        log(f"[sysid-racket] paddle restitution {e['value']:.3f} (95 % {e['ci95'][0]:.3f}-{e['ci95'][1]:.3f}; prior "
            f"{prior:.2f}) from {e['used']} hits ({e['refused']} refused); held-out departure speed error "
            f"{h['prior']:.3f} -> {h['fitted']:.3f} m/s")
    else:
        log(f"[sysid-racket] paddle restitution not identified: {e['why']}")
    return report


def figure(hits: list[Hit], e: dict, path: Path) -> Path | None:
    """Departure against approach speed per hit, with the fitted and the prior restitution's lines."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return None
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    if hits:
        x = np.array([h.approach_mps for h in hits])
        y = np.array([h.departure_mps for h in hits])
        ax.scatter(x, y, s=12, alpha=0.7, label=f"{len(hits)} hits")
        xx = np.array([0.0, float(x.max()) * 1.05])
        ax.plot(xx, e["prior"] * xx, "k--", lw=1, label=f"prior e = {e['prior']:.2f}")
        if e.get("identified"):
            ax.plot(xx, e["value"] * xx, "r-", lw=1.5,
                    label=f"fitted e = {e['value']:.3f} ({e['ci95'][0]:.3f}-{e['ci95'][1]:.3f})")
    ax.set_xlabel("approach speed along the face normal (m/s)")
    ax.set_ylabel("departure speed along the face normal (m/s)")
    ax.set_title("racket hits: speeds relative to the blade")
    if hits:
        ax.legend(loc="upper left", fontsize=8)
    else:
        ax.text(0.5, 0.5, "no racket hit read", ha="center", transform=ax.transAxes)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def check_files(ball_csv, joints_csv) -> None:
    """One InputError naming the file where an input is missing (before any work)."""
    for path in (ball_csv, joints_csv):
        if not Path(path).is_file():
            raise InputError("no such file", file=str(path))
