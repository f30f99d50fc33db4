"""What the loop found, written down: report.json (the issue's schema), residual PNGs before and
after, and ball_model.json for the envs; all into a temporary folder first, moved into place whole.

The residual diagnostics here also decide whether structure is left that no candidate explains.
"""

from __future__ import annotations

import math
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from ttjax import ball
from ttjax.runs import plt, replace_dir, save_figure, write_json
from ttjax.sysid import effects as E
from ttjax.sysid.loop import Evaluation, LoopConfig, Problem

AUTOCORR_WHITE = 0.25        # lag-1 residual autocorrelation above this is structure, not noise
IMPACT_WINDOW = 3            # samples either side of an impact counted as "at the impact"
FLAG_OVER_FLOOR = 3.0        # a flight the final fit leaves above this x the noise floor is flagged by id


def residuals(problem: Problem, ev: Evaluation, idx=None) -> np.ndarray:
    idx = np.arange(problem.traj.n_trajectories) if idx is None else idx
    data = {k: v[idx] for k, v in problem.data.items()}
    return problem.fitter.residuals(ev.shared, ev.local, data)


def _speed(t: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """(N, L) speed between consecutive points (the first point: the first step's)."""
    speed = np.zeros_like(t)
    dt = np.diff(t, axis=1)
    step = np.linalg.norm(np.diff(pos, axis=1), axis=-1) / np.where(dt > 0, dt, 1)
    speed[:, 1:] = step
    speed[:, 0] = step[:, 0]
    return speed


def _rms(d: np.ndarray, m: np.ndarray, mask: np.ndarray) -> float | None:
    mask = mask & m
    return float(np.sqrt(np.mean(d[mask] ** 2))) if mask.any() else None


def _corr(x: np.ndarray, d: np.ndarray, m: np.ndarray) -> float:
    x, y = x[m], d[m]
    if x.std() == 0:
        return 0.0
    return float(np.corrcoef(x, y)[0, 1])


def _lag1(r: np.ndarray, m: np.ndarray) -> float:
    """Lag-1 autocorrelation of the residual along each trajectory (white noise ~ 0)."""
    pair = m[:, 1:] & m[:, :-1]
    a, b = r[:, 1:][pair], r[:, :-1][pair]
    a, b = a - a.mean(0), b - b.mean(0)
    return float(np.sum(a * b) / np.sqrt(np.sum(a * a) * np.sum(b * b)))


def _dominant_period(r: np.ndarray, m: np.ndarray, median_dt: float) -> dict:
    """Dominant period: power of the residual (pooled over trajectories and axes) by frequency."""
    n_fft = 64
    seg = np.where(m[..., None], r, 0.0)[:, :n_fft]
    spec = (np.abs(np.fft.rfft(seg, axis=1)) ** 2).sum((0, 2))
    freqs = np.fft.rfftfreq(seg.shape[1], d=median_dt)
    peak = int(np.argmax(spec[1:]) + 1) if len(spec) > 1 else 0
    return {"dominant_frequency_hz": float(freqs[peak]) if peak else 0.0,
            "dominant_power_fraction": float(spec[peak] / spec.sum()) if peak else 0.0,
            # The lowest non-zero bin is one period per window: power there is a slow trend, not a period.
            "frequency_resolution_hz": float(freqs[1]) if len(freqs) > 1 else 0.0}


def _flight_frame_rms(ev: Evaluation, r: np.ndarray, m: np.ndarray) -> dict:
    """Each trajectory's residual in its own flight frame (horizontal direction of travel, across
    it, vertical): timing errors show along the flight, a bad bounce or lift vertically."""
    vel = ev.local[:, E.LOCAL_INDEX["vel0_mps"]].astype(np.float64)
    along = vel * np.array([1.0, 1.0, 0.0])
    along /= np.maximum(np.linalg.norm(along, axis=1, keepdims=True), 1e-9)
    across = np.cross(np.array([0.0, 0.0, 1.0]), along)
    frame_rms = {}
    for name, axis in (("along_flight", along), ("across_flight", across)):
        comp = np.einsum("nlk,nk->nl", r, axis)
        frame_rms[name] = float(np.sqrt(np.mean(comp[m] ** 2)))
    frame_rms["vertical"] = float(np.sqrt(np.mean(r[..., 2][m] ** 2)))
    return frame_rms


def _common_fraction(t: np.ndarray, r: np.ndarray, d: np.ndarray, m: np.ndarray, median_dt: float) -> float:
    """How much of the error all trajectories share at the same time since their first detection
    (a missing shared effect) rather than each its own."""
    bins = np.floor(t / max(2.0 * median_dt, 1e-6)).astype(int)
    rb, inv = np.unique(bins[m], return_inverse=True)
    cnt_b = np.bincount(inv)
    mean_b = np.stack([np.bincount(inv, r[..., k][m]) / cnt_b for k in range(3)], 1)
    left = np.mean(np.sum((r[m] - mean_b[inv]) ** 2, -1))
    return float(1.0 - left / max(np.mean(d[m] ** 2), 1e-30))


def spins(problem: Problem, ev: Evaluation) -> np.ndarray:
    """(N, 3) the spins the model flies in `ev` (rad/s): the spin slot through effects.bounded_spin, 0 on a toss."""
    return E.physical_local(ev.local, problem.toss)[:, E.LOCAL_INDEX["spin0_radps"]]


def _spin_vs_rmse(spin: np.ndarray, count: np.ndarray, per: np.ndarray) -> dict:
    """Does the fit get worse the less a trajectory spins? (A ball with little spin can wobble:
    erratic aerodynamic forces no deterministic per-throw spin reproduces.) spin (N, 3) rad/s."""
    w = np.linalg.norm(spin[count > 0], axis=1)
    rank = lambda x: np.argsort(np.argsort(x)).astype(float)
    rho = float(np.corrcoef(rank(w), rank(per))[0, 1])
    low = w <= np.median(w)
    return {"rank_correlation": rho,
            "median_rmse_m_lower_half_spin": float(np.median(per[low])),
            "median_rmse_m_upper_half_spin": float(np.median(per[~low])),
            "median_spin_radps_lower_half": float(np.median(w[low])),
            "median_spin_radps_upper_half": float(np.median(w[~low]))}


def residual_structure(problem: Problem, ev: Evaluation) -> dict:
    """How the residual of a fit looks: by phase around impacts, its correlation with time,
    speed and height, lag-1 autocorrelation, dominant period, per-axis bias, the flight-frame
    components, the spread over trajectories, the part all trajectories share, and (with a free
    spin) whether the less-spinning trajectories fit worse."""
    r = residuals(problem, ev)
    m = problem.seg.inlier
    d = np.linalg.norm(r, axis=-1)
    t = problem.traj.t_s
    pos = problem.traj.pos_m
    dt = np.diff(t, axis=1)
    t_imp = problem.seg.impact_t_s
    near = np.zeros_like(m)
    median_dt = float(np.median(dt[problem.traj.valid[:, 1:]]))
    for k in range(t_imp.shape[1]):
        near |= np.abs(t - np.nan_to_num(t_imp[:, k:k + 1], nan=-1e9)) <= IMPACT_WINDOW * median_dt
    # How the error is spread over trajectories.
    count = m.sum(1)
    per = np.sqrt(np.where(m, d ** 2, 0.0).sum(1) / np.maximum(count, 1))[count > 0]
    out = {
        "rmse_m": float(np.sqrt(np.mean(d[m] ** 2))),
        "rmse_before_first_bounce_m": _rms(d, m, problem.early > 0),
        "rmse_within_3_samples_of_impacts_m": _rms(d, m, near),
        "rmse_after_first_bounce_m": _rms(d, m, problem.late),
        "corr_abs_residual_with_time": _corr(t, d, m),
        "corr_abs_residual_with_speed": _corr(_speed(t, pos), d, m),
        "corr_abs_residual_with_height": _corr(pos[..., 2], d, m),
        "lag1_autocorrelation": _lag1(r, m),
        **_dominant_period(r, m, median_dt),
        "mean_residual_m": r[m].mean(0).tolist(),
        "rmse_flight_frame_m": _flight_frame_rms(ev, r, m),
        "per_trajectory_rmse_m": {"median": float(np.median(per)), "p90": float(np.percentile(per, 90)),
                                  "max": float(per.max()), "fraction_within_1.3x_floor":
                                  float(np.mean(per <= 1.3 * problem.seg.noise_floor_m))},
        "common_over_trajectories_fraction": _common_fraction(t, r, d, m, median_dt),
    }
    spin = E.LOCAL_INDEX["spin0_radps"]
    if E.free_masks(ev.effects)[1][spin].any() and (count > 0).sum() >= 8:
        out["spin_vs_per_trajectory_rmse"] = _spin_vs_rmse(spins(problem, ev), count, per)
    return out


def _describe(struct: dict, floor: float) -> str:
    parts = [f"residual RMS {struct['rmse_m'] * 1e3:.1f} mm vs noise floor {floor * 1e3:.1f} mm"]
    for key, label in (("rmse_before_first_bounce_m", "before the first bounce"),
                       ("rmse_within_3_samples_of_impacts_m", "at impacts"),
                       ("rmse_after_first_bounce_m", "after the first bounce")):
        if struct[key] is not None:
            parts.append(f"{label} {struct[key] * 1e3:.1f} mm")
    parts.append(f"lag-1 autocorrelation {struct['lag1_autocorrelation']:.2f}")
    for key in ("time", "speed", "height"):
        c = struct[f"corr_abs_residual_with_{key}"]
        if abs(c) > 0.3:
            parts.append(f"|residual| grows with {key} (r = {c:.2f})")
    if struct["dominant_power_fraction"] > 0.3:
        if struct["dominant_frequency_hz"] > 1.5 * struct.get("frequency_resolution_hz", 0.0):
            parts.append(f"periodic at {struct['dominant_frequency_hz']:.1f} Hz")
        else:
            parts.append(f"{struct['dominant_power_fraction']:.0%} of its power in the lowest frequency bin "
                         f"({struct['dominant_frequency_hz']:.1f} Hz: a trend over the flight, not a period)")
    fr = struct["rmse_flight_frame_m"]
    parts.append(f"along the flight {fr['along_flight'] * 1e3:.1f} mm, across {fr['across_flight'] * 1e3:.1f} mm, "
                 f"vertical {fr['vertical'] * 1e3:.1f} mm")
    pt = struct["per_trajectory_rmse_m"]
    parts.append(f"per trajectory median {pt['median'] * 1e3:.1f} mm, 90th percentile {pt['p90'] * 1e3:.1f} mm, "
                 f"{pt['fraction_within_1.3x_floor']:.0%} within 1.3x the floor")
    parts.append(f"{struct['common_over_trajectories_fraction']:.0%} of the residual power is common to all "
                 f"trajectories at the same time since the first detection")
    sp = struct.get("spin_vs_per_trajectory_rmse")
    if sp and abs(sp["rank_correlation"]) > 0.3:
        parts.append(f"trajectories with {'less' if sp['rank_correlation'] < 0 else 'more'} fitted spin fit worse "
                     f"(rank correlation {sp['rank_correlation']:.2f}: median "
                     f"{sp['median_rmse_m_lower_half_spin'] * 1e3:.1f} mm for the less-spinning half, |spin| "
                     f"~{sp['median_spin_radps_lower_half']:.0f} rad/s, vs {sp['median_rmse_m_upper_half_spin'] * 1e3:.1f} mm"
                     f" at ~{sp['median_spin_radps_upper_half']:.0f} rad/s)")
    return "; ".join(parts)


def _params_table(ev: Evaluation, spin: np.ndarray) -> dict:
    """Shared values with 1-sigma uncertainties (free ones) and per-trajectory latent summaries (spin (N, 3):
    the spins the model flies, rad/s)."""
    fs, fl = E.free_masks(ev.effects)
    sd = np.sqrt(np.clip(np.diag(ev.shared_cov), 0, None))
    out = {}
    for slot in E.SHARED_SLOTS:
        sl = E.SHARED_INDEX[slot.name]
        val = ev.shared[sl]
        entry = {"value": val.tolist() if slot.size > 1 else float(val[0]), "free": bool(fs[sl].any()),
                 "doc": slot.doc}
        if fs[sl].any():
            entry["sd"] = sd[sl].tolist() if slot.size > 1 else float(sd[sl][0])
        out[slot.name] = entry
    if fl[E.LOCAL_INDEX["spin0_radps"]].any():
        out["spin0_radps_per_trajectory"] = {"mean": spin.mean(0).tolist(), "std": spin.std(0).tolist(),
                                             "median_sd": np.median(ev.local_sd[:, E.LOCAL_INDEX["spin0_radps"]], 0).tolist()}
    units = {ball.TABLE_NORMAL_TILT: "rad, about x and y", ball.TABLE_RESTITUTION_KICK: "1, added to the law's e",
             ball.TABLE_SPIN_KICK: "rad/s, world frame, added to the spin the bounce leaves with",
             ball.DRAG_KD_OFFSET: "1/m, added to the law's quadratic drag Kd"}
    for slot in E.scatter_slots(ev.effects):
        out[slot + "_per_trajectory"] = {**scatter_latent(ev, slot), "doc": (
            f"each trajectory's own value ({units[slot]}) about the laws; 'scatter' is their root mean square over "
            f"the trajectories whose flight fixed them, less the fits' own uncertainty, which ball_model.json carries "
            f"as {E.SCATTER_SLOTS[slot][0]} for the envs; 'mean' is over those trajectories, and where it is "
            "large against their spread about it ('systematic') the laws miss a part common to the trajectories; "
            "'r2_on_initial_velocity', per component, the share of their variance an affine function of the "
            "throw's initial velocity explains (near 1: a law of the incoming ball, not a scatter)")}
    return out


def scatter_latent(ev: Evaluation, slot: str) -> dict:
    """Summary of a scatter latent (E.SCATTER_SLOTS) over the trajectories whose flight (or bounce) fixed it."""
    sl = E.LOCAL_INDEX[slot]
    value, sd = ev.local[:, sl].astype(np.float64), ev.local_sd[:, sl].astype(np.float64)
    seen = np.where(np.isfinite(sd), sd, np.inf) < E.SCATTER_SLOTS[slot][1]     # (n, size), per component
    count = seen.sum(0)
    mean = np.where(seen, value, 0.0).sum(0) / np.maximum(count, 1)
    about = np.sqrt(np.where(seen, (value - mean) ** 2, 0.0).sum(0) / np.maximum(count - 1, 1))
    both = seen.all(1)
    return {"trajectories_seen": count.tolist(), "mean": mean.tolist(), "std": about.tolist(),
            "median_sd": [float(np.median(sd[seen[:, k], k])) if count[k] else None for k in range(len(count))],
            "scatter": E.scatter(ev.local, ev.local_sd, slot).tolist(),
            # the mean more than its spread about it: not a scatter about the law, a law that is off
            "systematic": bool(np.any((count > 1) & (np.abs(mean) > about))),
            "r2_on_initial_velocity": _r2_on(value[both], ev.local[both][:, E.LOCAL_INDEX["vel0_mps"]])
            if both.sum() > 4 else None}


def _r2_on(y: np.ndarray, x: np.ndarray) -> list[float]:
    """Per column of y (N, k), the share of its variance a least-squares affine function of x (N, m) explains."""
    y, x = np.asarray(y, np.float64), np.asarray(x, np.float64)
    d = np.c_[x, np.ones(len(x))]
    if len(y) <= d.shape[1] + 1:
        return [float("nan")] * y.shape[1]
    coef, *_ = np.linalg.lstsq(d, y, rcond=None)
    res = y - d @ coef
    var = y.var(0)
    return [float(1.0 - r.var() / v) if v > 0 else 0.0 for r, v in zip(res.T, var)]


LAW_LIKE_R2 = 0.5             # a scatter whose variance the initial velocity explains beyond this is partly a law
COMMON_SPIN_Z = 3.0           # a mean spin this many standard errors off zero is common to the throws
HEADING_SPREAD_DEG = 15.0     # throws whose horizontal headings spread less fly "in one direction"


def common_spin(spin_radps: np.ndarray, vel_mps: np.ndarray, magnus_km: float, drag_kd_per_m: float) -> dict:
    """What the fitted per-trajectory spins share. spin_radps, vel_mps (N, 3) in the fit's frame
    (z up, the table's normal). A mean spin about the table's normal that is significantly off zero is
    a sidespin common to the throws; where they all fly one way, a wind across them pushes them the
    same way (Magnus k_M w_z |v_h| against the drag Kd |v| w_perp, both proportional to the speed), and
    the table's friction leaves the spin about its normal alone, so neither flight nor bounce tells
    the two apart: `equivalent_cross_wind_mps` is the wind that would do what the common sidespin does
    (under the quadratic drag Kd; a spin-dependent drag term would make it a little smaller)."""
    n = len(spin_radps)
    mean = spin_radps.mean(0)
    se = spin_radps.std(0, ddof=1) / math.sqrt(n) if n > 1 else np.full(3, np.inf)
    heading = np.arctan2(vel_mps[:, 1], vel_mps[:, 0])
    r = np.hypot(np.cos(heading).mean(), np.sin(heading).mean())
    spread = float(np.degrees(math.sqrt(-2.0 * math.log(max(r, 1e-12)))))      # circular std
    out = {"mean_radps": mean.tolist(), "standard_error_radps": se.tolist(), "heading_spread_deg": spread}
    if abs(mean[2]) > COMMON_SPIN_Z * se[2] and spread < HEADING_SPREAD_DEG and drag_kd_per_m > 0:
        v = vel_mps.mean(0)
        v_h = np.array([v[0], v[1], 0.0]) / max(math.hypot(v[0], v[1]), 1e-9)
        speed_ratio = float(np.mean(np.hypot(vel_mps[:, 0], vel_mps[:, 1]) / np.linalg.norm(vel_mps, axis=1)))
        wind = magnus_km * mean[2] * speed_ratio / drag_kd_per_m * np.cross([0.0, 0.0, 1.0], v_h)
        out["equivalent_cross_wind_mps"] = wind.tolist()
        out["note"] = (f"the throws share a sidespin of {mean[2]:+.1f} +- {se[2]:.1f} rad/s about the table's normal and "
                       f"fly within {spread:.0f} deg of one heading: a wind of {np.linalg.norm(wind):.2f} m/s across "
                       f"them would look the same (spin and wind cannot be told apart from these throws; "
                       f"throws in several directions could)")
    return out


def _portable(path: str) -> str:
    """A data file's name as a model file records it: relative to the working directory where it lies
    inside it, else its file name alone (no machine's folder layout in a file meant to be shared)."""
    p = Path(path)
    if not p.is_absolute():
        return str(p)
    try:
        return str(p.relative_to(Path.cwd()))
    except ValueError:
        return p.name


def flagged_flights(problem: Problem, ev: Evaluation, factor: float = FLAG_OVER_FLOOR) -> list[dict]:
    """The flights the fit `ev` leaves above `factor` x the noise floor (RMS 3-D distance over the flight's
    inliers), worst first, each with its likely cause: the largest velocity change inside it that the
    segmentation did not cut (`segment.uncut_jumps`: an impact it has no surface for, e.g. a racket touch),
    else a flight the laws do not fit. (A jump with fewer than segment.WEAK_HIT_MIN_SIDE detections between
    it and a cut impact is not seen.)"""
    from ttjax.sysid import segment as S

    d = np.linalg.norm(residuals(problem, ev), axis=-1)
    m = problem.seg.inlier
    count = m.sum(1)
    per = np.sqrt(np.where(m, d ** 2, 0.0).sum(1) / np.maximum(count, 1))
    bad = np.nonzero((count > 0) & (per > factor * problem.seg.noise_floor_m))[0]
    if not len(bad):
        return []
    uncut = S.uncut_jumps(problem.traj, problem.seg)
    jump, t_hit, p_hit = uncut.jump_mps, uncut.t_s, uncut.pos_m
    out = []
    for i in bad[np.argsort(-per[bad])]:
        k = int(np.argmax(jump[i]))
        if jump[i, k] > S.IMPACT_MIN_JUMP_MPS:
            cause = (f"an impact the segmentation did not cut: the velocity changes by {jump[i, k]:.1f} m/s at t = "
                     f"{t_hit[i, k]:.3f} s, at {np.round(p_hit[i, k], 2).tolist()} m")
        else:
            cause = "no velocity jump above the impact floor: a flight the laws do not fit"
        out.append({"id": problem.traj.traj_id[i], "rmse_m": float(per[i]), "over_floor": float(per[i] / problem.seg.noise_floor_m),
                    "likely_cause": cause})
    return out


def on_bounds(ev: Evaluation, spin: np.ndarray | None = None) -> list[dict]:
    """The free fitted quantities that end on a bound: within effects.ON_BOUND_FRACTION of their box's range
    from one of its ends (effects.Slot lo/hi, the fit's constraints), a shared value by name and component, a
    per-trajectory one by how many trajectories sit there; and spins (spin (N, 3), the spins the model flies;
    default those of ev.local) within that fraction of effects.SPIN_MAX_RADPS in magnitude."""
    fs, fl = E.free_masks(ev.effects)
    out = []
    if fl[E.LOCAL_INDEX["spin0_radps"]].any():
        spin = E.physical_local(ev.local)[:, E.LOCAL_INDEX["spin0_radps"]] if spin is None else spin
        at = np.linalg.norm(np.asarray(spin, np.float64), axis=1) >= (1.0 - E.ON_BOUND_FRACTION) * E.SPIN_MAX_RADPS
        if at.any():
            out.append({"quantity": "spin0_radps", "scope": "per trajectory", "bounds": [0.0, E.SPIN_MAX_RADPS],
                        "components": "magnitude", "count": int(at.sum())})
    for slots, index, free, values, scope in ((E.SHARED_SLOTS, E.SHARED_INDEX, fs, ev.shared[None], "shared"),
                                              (E.LOCAL_SLOTS, E.LOCAL_INDEX, fl, ev.local, "per trajectory")):
        for slot in slots:
            sl = index[slot.name]
            if slot.name == "spin0_radps" or not free[sl].any() or not (np.isfinite(slot.lo) and np.isfinite(slot.hi)):
                continue
            v = np.asarray(values[:, sl], np.float64)
            tol = E.ON_BOUND_FRACTION * (slot.hi - slot.lo)
            at = (v <= slot.lo + tol) | (v >= slot.hi - tol)
            if at.any():
                out.append({"quantity": slot.name, "scope": scope, "bounds": [slot.lo, slot.hi],
                            "components": np.nonzero(at.any(0))[0].tolist(), "count": int(at.any(1).sum())})
    return out


def _scatter_notes(final: Evaluation) -> str:
    """The summary's words on the scatters of last resort in `final` (their spreads, what is systematic
    or law-like in them), each starting with "; "."""
    note = ""
    if "bounce_scatter" in final.effects:
        sx, sy = (1e3 * E.normal_scatter(final.local, final.local_sd)).tolist()
        se = float(E.scatter(final.local, final.local_sd, ball.TABLE_RESTITUTION_KICK)[0])
        note += (f"; the bounces do not repeat: each throw's contact normal is turned its own way, by {sx:.1f} and "
                 f"{sy:.1f} mrad (spread about x and y), and its restitution by {se:.3f}, from throw to throw, which "
                 f"nothing before a bounce shows, so a forecast across a bounce keeps that scatter")
    if "bounce_spin_scatter" in final.effects:
        kick = scatter_latent(final, ball.TABLE_SPIN_KICK)
        note += (f"; the spin a bounce leaves with does not repeat either: {np.round(kick['scatter'], 1).tolist()} "
                 f"rad/s (spread about x, y, z) about the contact law")
        if kick["systematic"]:
            note += (f", with a mean of {np.round(kick['mean'], 1).tolist()} rad/s over the throws: a part common to "
                     "the bounces that the contact laws of the library miss")
    if "drag_scatter" in final.effects:
        drag = scatter_latent(final, ball.DRAG_KD_OFFSET)
        kd = float(final.shared[E.SHARED_INDEX["drag_kd_per_m"]][0])
        note += (f"; the drag does not repeat: each throw's quadratic drag departs from the law's Kd {kd:.4f} 1/m by its "
                 f"own {drag['scatter'][0]:.4f} 1/m (spread)")
        r2 = (drag["r2_on_initial_velocity"] or [0.0])[0]
        law_like = ([f"with a mean of {drag['mean'][0]:+.4f} 1/m"] if drag["systematic"] else []) + (
            [f"{r2:.0%} of its variance explained by the initial velocity"] if r2 > LAW_LIKE_R2 else [])
        if law_like:
            note += ", " + " and ".join(law_like) + ": partly a law of the throw that the library's drag laws miss"
    if E.scatter_slots(final.effects):
        note += "; ball_model.json carries the spreads for the envs to draw each episode's bounce and drag from"
    return note


def _flag_notes(bounded: list[dict], flagged: list[dict]) -> str:
    """The summary's words on the quantities on a bound and the flights flagged, each starting with "; "."""
    note = ""
    if bounded:
        note += "; on a bound: " + ", ".join(f"{b['quantity']} ({b['count']} {'trajectories' if b['scope'] != 'shared' else 'value'})"
                                             for b in bounded)
    if flagged:
        uncut = sum(f["likely_cause"].startswith("an impact") for f in flagged)
        note += (f"; {len(flagged)} flights fit above {FLAG_OVER_FLOOR:g}x the floor (diagnosis.flagged_flights, by id"
                 f"{f', {uncut} with an impact the segmentation did not cut' if uncut else ''})")
    return note


def build(problem: Problem, result: dict, config: LoopConfig, extra: dict) -> dict:
    base, final = result["baseline"], result["final"]
    floor = problem.seg.noise_floor_m
    struct_before = residual_structure(problem, base)
    struct_after = residual_structure(problem, final)
    holdout_ratio = final.holdout_rmse / floor
    structured = (struct_after["lag1_autocorrelation"] > AUTOCORR_WHITE and
                  final.holdout_rmse > config.floor_stop * floor)
    unexplained = bool(holdout_ratio > config.unexplained_ratio or structured)
    accepted = list(final.effects)      # after the backward check (steps with "check" say what it changed)
    runner_up = sorted([s for s in result["steps"] if not s["accepted"] and s.get("holdout_rmse_m") is not None
                        and "check" not in s],
                       key=lambda s: (s["round"], -(s.get("relative_gain") or -1)))
    if unexplained:
        summary = ("structure is left that no candidate explains: " + _describe(struct_after, floor))
    elif accepted:
        summary = (f"added {', '.join(accepted)}: held-out RMSE {base.holdout_rmse * 1e3:.1f} -> "
                   f"{final.holdout_rmse * 1e3:.1f} mm ({holdout_ratio:.2f}x the noise floor), forecast "
                   f"{base.forecast_rmse * 1e3:.1f} -> {final.forecast_rmse * 1e3:.1f} mm")
    else:
        summary = (f"the starting model is at the noise floor (held-out {final.holdout_rmse * 1e3:.1f} mm, "
                   f"{holdout_ratio:.2f}x): nothing added")
    shared_spin = None
    if "magnus_spin" in final.effects:
        shared_spin = common_spin(spins(problem, final), final.local[:, E.LOCAL_INDEX["vel0_mps"]],
                                  float(final.shared[E.SHARED_INDEX["magnus_km"]][0]),
                                  float(final.shared[E.SHARED_INDEX["drag_kd_per_m"]][0]))
        if "note" in shared_spin:
            summary += "; " + shared_spin["note"]
    summary += _scatter_notes(final)
    flagged = flagged_flights(problem, final)
    bounded = on_bounds(final, spins(problem, final))
    summary += _flag_notes(bounded, flagged)
    terms = lambda ev: {"flight_terms": list(E.final_ball_model(problem.spec, problem.base_model, ev.effects).flight_terms),
                        "table_impact": E.final_ball_model(problem.spec, problem.base_model, ev.effects).table_impact,
                        "effects": list(ev.effects)}
    return {
        "n_trajectories": int(problem.traj.n_trajectories),
        "n_points": int(problem.traj.n_points),
        "outliers_rejected": int(problem.seg.outliers_rejected),
        "noise_floor_m": floor,
        "baseline": {"terms": terms(base), "rmse_m": base.rmse, "holdout_rmse_m": base.holdout_rmse,
                     "forecast_rmse_m": base.forecast_rmse},
        "steps": result["steps"],
        "final": {"terms": terms(final), "rmse_m": final.rmse, "holdout_rmse_m": final.holdout_rmse,
                  "forecast_rmse_m": final.forecast_rmse, "params": _params_table(final, spins(problem, final))},
        "unexplained": unexplained,
        "diagnosis": {
            "summary": summary,
            "residual_before": struct_before,
            "residual_after": struct_after,
            "holdout_over_noise_floor": holdout_ratio,
            "flagged_flights": flagged,
            "on_bounds": bounded,
            "forecast_reduction": (1.0 - final.forecast_rmse / base.forecast_rmse) if base.forecast_rmse else None,
            "runner_up": [{k: s.get(k) for k in ("round", "effect", "holdout_rmse_m", "forecast_rmse_m",
                                                  "relative_gain", "paired_z", "delta_bic")} for s in runner_up[:5]],
            **({"common_spin": shared_spin} if shared_spin is not None else {}),
            "noise_sigma_m_per_axis": problem.seg.noise_sigma_m.tolist(),
            "search_trajectories": int(len(result["search_idx"])),
            "nonfinite_fits": int(final.nonfinite),
            "fit_step_s": float(problem.spec.dt_s),
            "fit_contacts_per_step": int(problem.spec.model.max_impacts_per_step),
            **extra,
        },
    }


def _plot_time(problem: Problem, base: Evaluation, final: Evaluation, rb: np.ndarray, ra: np.ndarray, out: Path) -> str:
    """residuals_time.png: |residual| over time, baseline and final (rb, ra: their |residual|s)."""
    pyplot = plt()
    m = problem.seg.inlier
    t = problem.traj.t_s
    floor = problem.seg.noise_floor_m
    fig, ax = pyplot.subplots(1, 1, figsize=(8, 4))
    ax.scatter(t[m], rb[m] * 1e3, s=1, alpha=0.3, label=f"baseline ({base.rmse * 1e3:.1f} mm RMS)")
    ax.scatter(t[m], ra[m] * 1e3, s=1, alpha=0.3, label=f"final ({final.rmse * 1e3:.1f} mm RMS)")
    ax.axhline(floor * 1e3, color="k", lw=1, ls="--", label=f"noise floor {floor * 1e3:.1f} mm")
    ax.set_yscale("log")
    ax.set_xlabel("time since first detection (s)")
    ax.set_ylabel("|measured - predicted| (mm)")
    ax.legend(markerscale=8, fontsize=8)
    ax.set_title("residuals over time, before and after")
    save_figure(fig, out / "residuals_time.png")
    return "residuals_time.png"


def _plot_position(problem: Problem, base: Evaluation, final: Evaluation, rb: np.ndarray, ra: np.ndarray, out: Path) -> str:
    """residuals_position.png: |residual| against y and z."""
    pyplot = plt()
    m = problem.seg.inlier
    floor = problem.seg.noise_floor_m
    pos = problem.traj.pos_m
    fig, axes = pyplot.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, (k, label) in zip(axes, ((1, "y (m)"), (2, "z (m)"))):
        ax.scatter(pos[..., k][m], rb[m] * 1e3, s=1, alpha=0.3, label="baseline")
        ax.scatter(pos[..., k][m], ra[m] * 1e3, s=1, alpha=0.3, label="final")
        ax.axhline(floor * 1e3, color="k", lw=1, ls="--")
        ax.set_xlabel(label)
        ax.set_yscale("log")
    axes[0].set_ylabel("|residual| (mm)")
    axes[0].legend(markerscale=8, fontsize=8)
    fig.suptitle("residuals vs position")
    save_figure(fig, out / "residuals_position.png")
    return "residuals_position.png"


def _plot_impact(problem: Problem, base: Evaluation, final: Evaluation, rb: np.ndarray, ra: np.ndarray, out: Path) -> str:
    """residuals_impact.png: RMS residual by time from the first table bounce."""
    pyplot = plt()
    m = problem.seg.inlier
    t = problem.traj.t_s
    floor = problem.seg.noise_floor_m
    t_imp = problem.seg.first_table_impact_t_s()
    has = np.isfinite(t_imp)
    rel = (t - np.nan_to_num(t_imp)[:, None])
    sel = m & has[:, None]
    edges = np.linspace(-0.25, 0.25, 41)
    fig, ax = pyplot.subplots(1, 1, figsize=(8, 4))
    for r, label in ((rb, "baseline"), (ra, "final")):
        idx = np.digitize(rel[sel], edges)
        vals = r[sel]
        centres, rms = [], []
        for b in range(1, len(edges)):
            v = vals[idx == b]
            if len(v) >= 5:
                centres.append(0.5 * (edges[b - 1] + edges[b]))
                rms.append(np.sqrt(np.mean(v ** 2)) * 1e3)
        ax.plot(centres, rms, marker="o", ms=3, label=label)
    ax.axvline(0, color="grey", lw=1)
    ax.axhline(floor * 1e3, color="k", lw=1, ls="--", label="noise floor")
    ax.set_xlabel("time from the first table bounce (s)")
    ax.set_ylabel("RMS residual (mm)")
    ax.set_yscale("log")
    ax.legend(fontsize=8)
    ax.set_title("residuals around the bounce")
    save_figure(fig, out / "residuals_impact.png")
    return "residuals_impact.png"


def _per_traj(m: np.ndarray, r: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(N,) RMS of |residual| `r` over each trajectory's inliers `m`, and which have any."""
    cnt = m.sum(1)
    return np.sqrt(np.where(m, r ** 2, 0.0).sum(1) / np.maximum(cnt, 1)), cnt > 0


def _plot_trajectories(problem: Problem, base: Evaluation, final: Evaluation, rb: np.ndarray, ra: np.ndarray, out: Path) -> str:
    """residuals_trajectories.png: per-trajectory RMS, sorted (and with a free spin, against |spin|)."""
    pyplot = plt()
    m = problem.seg.inlier
    floor = problem.seg.noise_floor_m
    # Per trajectory: is the error everywhere or in a few throws, and (with a free spin) does it
    # follow how much a throw spins?
    pb_, ok = _per_traj(m, rb)
    pa_, _ = _per_traj(m, ra)
    spin = E.LOCAL_INDEX["spin0_radps"]
    spin_free = bool(E.free_masks(final.effects)[1][spin].any())
    fig, axes = pyplot.subplots(1, 2 if spin_free else 1, figsize=(11 if spin_free else 6, 4), squeeze=False)
    ax = axes[0, 0]
    ax.plot(np.sort(pb_[ok]) * 1e3, marker=".", ms=2, lw=0.8, label="baseline")
    ax.plot(np.sort(pa_[ok]) * 1e3, marker=".", ms=2, lw=0.8, label="final")
    ax.axhline(floor * 1e3, color="k", lw=1, ls="--", label="noise floor")
    ax.axhline(1.3 * floor * 1e3, color="k", lw=1, ls=":", label="1.3x floor")
    ax.set_yscale("log")
    ax.set_xlabel("trajectory (sorted by RMS)")
    ax.set_ylabel("per-trajectory RMS residual (mm)")
    ax.legend(fontsize=8)
    if spin_free:
        ax = axes[0, 1]
        w = np.linalg.norm(spins(problem, final), axis=1)
        ax.scatter(w[ok], pa_[ok] * 1e3, s=6, color="C1")
        ax.axhline(floor * 1e3, color="k", lw=1, ls="--")
        ax.set_xlabel("fitted |spin| at the first detection (rad/s)")
        ax.set_ylabel("final per-trajectory RMS (mm)")
        ax.set_yscale("log")
    fig.suptitle("residuals per trajectory")
    save_figure(fig, out / "residuals_trajectories.png")
    return "residuals_trajectories.png"


def _plots(problem: Problem, result: dict, out: Path) -> list[str]:
    base, final = result["baseline"], result["final"]
    rb = np.linalg.norm(residuals(problem, base), axis=-1)
    ra = np.linalg.norm(residuals(problem, final), axis=-1)
    return [plot(problem, base, final, rb, ra, out)
            for plot in (_plot_time, _plot_position, _plot_impact, _plot_trajectories)]


def _save_fit(path: Path, problem: Problem, result: dict) -> None:
    """fit.npz: what a further diagnosis or a ball sampler needs of the fit, per trajectory and point, in the
    frame the fit ran in (the world frame): traj_id (N,), t_s, pos_m (measured), inlier, segment (N, L[, 3]);
    for "baseline" and "final": <name>_pred_m (N, L, 3, the model's positions), <name>_shared (q,),
    <name>_local (N, p: the quantities the model flies, effects.physical_local: spins bounded, 0 on a toss),
    <name>_local_param (the fit's parameters of them) and <name>_local_sd (of the parameters), <name>_holdout_sse / _forecast_sse (N,, m^2); local_slots and
    shared_slots name the columns (name:start:size)."""
    traj, seg = problem.traj, problem.seg
    arrays = {"traj_id": np.asarray(traj.traj_id), "t_s": traj.t_s, "pos_m": traj.pos_m, "inlier": seg.inlier,
              "segment": seg.segment, "noise_floor_m": np.float64(seg.noise_floor_m),
              "local_slots": np.array([f"{s.name}:{E.LOCAL_INDEX[s.name].start}:{s.size}" for s in E.LOCAL_SLOTS]),
              "shared_slots": np.array([f"{s.name}:{E.SHARED_INDEX[s.name].start}:{s.size}" for s in E.SHARED_SLOTS])}
    for name in ("baseline", "final"):
        ev = result[name]
        arrays[f"{name}_effects"] = np.array(list(ev.effects) or [""])
        arrays[f"{name}_pred_m"] = traj.pos_m + residuals(problem, ev)     # residual = model - measured
        arrays[f"{name}_shared"], arrays[f"{name}_local_sd"] = ev.shared, ev.local_sd
        arrays[f"{name}_local"] = E.physical_local(ev.local, problem.toss).astype(np.asarray(ev.local).dtype)
        arrays[f"{name}_local_param"] = ev.local
        for k in ("insample_sse", "holdout_sse", "forecast_sse", "count", "forecast_count"):
            if getattr(ev, k) is not None:
                arrays[f"{name}_{k}"] = getattr(ev, k)
    np.savez_compressed(path, **arrays)


def write(out_dir: str | Path, problem: Problem, result: dict, config: LoopConfig, extra: dict) -> dict:
    """Write report.json, the PNGs and ball_model.json; the folder appears complete or not at all (an
    existing one is replaced whole)."""
    out_dir = Path(out_dir)
    report = build(problem, result, config, extra)
    final = result["final"]
    model = E.final_ball_model(problem.spec, problem.base_model, final.effects)
    gao_model, _ = ball.gao_model()
    # The fit ran RK4; the file keeps RK4 at the ball module's own RK4 step (gao preset).
    model = model.replace(integrator="rk4", dt_s=gao_model.dt_s)
    params = E.final_ball_params(problem.base_params, problem.fixed, final.shared, final.effects, final.local,
                                 final.local_sd)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out_dir.name}.", dir=out_dir.parent))
    try:
        report["diagnosis"]["plots"] = _plots(problem, result, tmp)
        ball.save_model(tmp / "ball_model.json", model, params,
                        source=f"ttjax sysid on {_portable(problem.traj.source)}: effects {list(final.effects)}")
        write_json(tmp / "report.json", report)
        _save_fit(tmp / "fit.npz", problem, result)
        replace_dir(tmp, out_dir)   # an earlier report there is replaced whole, never mixed with this one
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return report
