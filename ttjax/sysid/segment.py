"""Split recorded trajectories into flights and impacts, reject false detections, measure the noise.

Everything is a batched local polynomial fit over padded (N, L) arrays: a false
detection disagrees with the flight on both of its sides, an impact is where
the left and right flights disagree in velocity, and the sensor noise is the
residual of local cubic fits inside flights, corrected for their leverage.
"""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ttjax import constants as C
from ttjax.errors import InputError
from ttjax.sysid.io import Trajectories

# Local-fit windows in samples (not seconds) so the rules hold at any frame rate.
SIDE_WINDOW = 6          # one-sided quadratic extrapolation for outliers and impacts
NOISE_HALF_WINDOW = 6    # centred cubic fit (13 samples) for the noise floor
OUTLIER_SCALE = 6.0      # x median one-sided prediction error
OUTLIER_PASSES = 12      # at most; passes stop when no flag changes
IMPACT_MIN_JUMP_MPS = 1.5
IMPACT_JUMP_SCALE = 6.0  # x median velocity disagreement between the two sides
IMPACT_MAX_THRESHOLD_MPS = 4.0   # a jump threshold above this (noisy data) would miss slow bounces:
# The side windows of the impact search, tried in this order until the threshold is below that (the
# lowest threshold kept): longer ones average noise down; shorter ones serve low frame rates, where six
# samples (0.2 s at 30 Hz) reach across a neighbouring impact (a net hit before the bounce).
IMPACT_SIDE_WINDOWS = (SIDE_WINDOW, 2 * SIDE_WINDOW, 4 * SIDE_WINDOW, SIDE_WINDOW - 1, SIDE_WINDOW - 2)
# Impacts kept per trajectory: at least this many columns (a launcher throw's one or two bounces fit),
# more where a trajectory shows more (a rally: ~13 impacts in 5 s). Until 2026-12-25 it was also the most
# kept, and everything after a recording's fourth impact was one segment (70 % of a rally dropped).
MIN_IMPACT_COLUMNS = 4
TIME_UNIT_S = 0.05       # polynomial time scaling, for well-conditioned normal equations
MIN_PIECE_POINTS = 12    # a flight cut off by an impact the model cannot make is kept from this many inliers


@dataclasses.dataclass(frozen=True)
class Segmentation:
    """Per-point inlier flags and flight segment ids, impacts, and the noise estimate.

    impact_t_s / impact_pos_m: (N, K) / (..., 3), NaN where none (K: the most impacts of a
    trajectory, at least MIN_IMPACT_COLUMNS);
    impact_is_table: ball moving down before and up after; segment: (N, L)
    number of impacts before each point; noise_sigma_m: (3,) per-axis sensor
    noise; noise_floor_m: RMS 3-D distance a perfect model would leave.
    """

    inlier: np.ndarray
    segment: np.ndarray
    impact_t_s: np.ndarray
    impact_pos_m: np.ndarray
    impact_is_table: np.ndarray
    noise_sigma_m: np.ndarray
    noise_floor_m: float
    n_noise_points: int
    outliers_rejected: int

    def first_table_impact_t_s(self) -> np.ndarray:
        t = np.where(self.impact_is_table, self.impact_t_s, np.inf)
        first = t.min(axis=1)
        return np.where(np.isfinite(first), first, np.nan)


def _window_fit(t, pos, weight, index, t_eval, degree, min_count=None):
    """Weighted polynomial fits of pos over `index` windows, evaluated at t_eval.

    t: (N, L); pos: (N, L, 3); weight: (N, L); index: (L, W) or per row (N, L, W) window
    members (out-of-range entries clipped, their weight zeroed); t_eval: (N, L).
    Returns position, velocity at t_eval, leverage of the point itself when it
    is a window member (else 0), and the number of weighted members.
    """
    n, length = t.shape
    if index.ndim == 2:
        index = np.broadcast_to(index, (n,) + index.shape)
    in_range = (index >= 0) & (index < length)
    idx = np.clip(index, 0, length - 1)
    flat = idx.reshape(n, -1)
    tw = np.take_along_axis(t, flat, 1).reshape(idx.shape)                       # (N, L, W)
    pw = np.take_along_axis(pos, flat[..., None], 1).reshape(idx.shape + (3,))    # (N, L, W, 3)
    ww = np.take_along_axis(weight, flat, 1).reshape(idx.shape) * in_range
    tau = (tw - t_eval[..., None]) / TIME_UNIT_S
    powers = np.arange(degree + 1)
    design = tau[..., None] ** powers                # (N, L, W, D)
    normal = np.einsum("nlwd,nlw,nlwe->nlde", design, ww, design)
    normal += 1e-9 * np.eye(degree + 1)
    rhs = np.einsum("nlwd,nlw,nlwk->nldk", design, ww, pw)
    count = ww.sum(-1)
    enough = count >= (degree + 2 if min_count is None else min_count)
    normal = np.where(enough[..., None, None], normal, np.eye(degree + 1))
    coef = np.linalg.solve(normal, rhs)              # (N, L, D, 3)
    position = coef[:, :, 0]
    velocity = coef[:, :, 1] / TIME_UNIT_S
    inv00 = np.linalg.inv(normal)[:, :, 0, 0]        # leverage of a member at tau = 0
    return position, velocity, inv00, count, enough


def masked_quadratic(tau: np.ndarray, pos: np.ndarray, weight: np.ndarray):
    """Weighted quadratic fits of pos (N, L, 3) in the caller's time variable tau (N, L), one per
    row over the points of weight (N, L): coefficients (N, 3, 3) [power, axis] and each row's
    residual RMS with 3 dof removed (the caller scales tau for conditioning)."""
    design = tau[..., None] ** np.arange(3)
    normal = np.einsum("nld,nl,nle->nde", design, weight, design) + 1e-9 * np.eye(3)
    coef = np.linalg.solve(normal, np.einsum("nld,nl,nlk->ndk", design, weight, pos))
    resid = np.linalg.norm(np.einsum("nld,ndk->nlk", design, coef) - pos, axis=-1)
    rms = np.sqrt(np.sum(weight * resid ** 2, 1) / np.maximum(weight.sum(1) - 3, 1))
    return coef, rms


def _local_max(x: np.ndarray, k: int) -> np.ndarray:
    """(N, L) bool: x is the largest within +-k samples of its row (ties count as the largest)."""
    padded = np.pad(x, ((0, 0), (k, k)))
    return x >= np.lib.stride_tricks.sliding_window_view(padded, 2 * k + 1, axis=1).max(-1)


def _neighbours(inlier: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """(N, L, k) indices of each point's k previous and k next inliers (the point itself left out;
    -1 where a side has fewer)."""
    n, length = inlier.shape
    order = np.argsort(~inlier, axis=1, kind="stable")      # each row's inlier indices first, in order
    n_in = inlier.sum(1)[:, None, None]
    before = (np.cumsum(inlier, 1) - inlier)[..., None]      # inliers strictly before each point

    def at(rank):
        idx = np.take_along_axis(order, np.clip(rank, 0, length - 1).reshape(n, -1), 1).reshape(rank.shape)
        return np.where((rank >= 0) & (rank < n_in), idx, -1)
    return at(before - np.arange(k, 0, -1)), at(before + inlier[..., None] + np.arange(k))


def _outliers(traj: Trajectories) -> np.ndarray:
    # Each point is predicted from the SIDE_WINDOW inliers before it and those after it (not the
    # neighbouring samples: false detections in a cluster, a reflection on the table at a bounce,
    # would otherwise leave a window too few inliers to judge the real points between them).
    t, pos, valid = traj.t_s, traj.pos_m, traj.valid
    inlier = valid.copy()
    w = valid.astype(float)            # the windows hold inliers only: every valid point weighs 1
    for _ in range(OUTLIER_PASSES):
        errs = []
        for index in _neighbours(inlier, SIDE_WINDOW):
            pred, _, _, _, ok = _window_fit(t, pos, w, index, t, 2)
            err = np.linalg.norm(pos - pred, axis=-1)
            errs.append(np.where(ok, err, np.inf))
        err = np.minimum(*errs)
        scale = np.median(err[inlier & np.isfinite(err)])
        bad = np.isfinite(err) & (err > OUTLIER_SCALE * scale)
        # A false detection spoils the windows of the real points beside it, so of the points an
        # inlier's windows condemn only the worst within +-SIDE_WINDOW samples goes in a pass (the
        # next pass judges its neighbours without it); with many false detections close together
        # (10 % of frames) rejecting them all at once took whole stretches of real flight with them.
        worst = _local_max(np.where(inlier & np.isfinite(err), err, 0.0), SIDE_WINDOW)
        # A point no side can predict (isolated by gaps) keeps its flag: the fit's robust weights judge it.
        new = valid & np.where(np.isfinite(err), ~(bad & (worst | ~inlier)), inlier)
        if np.array_equal(new, inlier):
            break
        inlier = new
    return inlier


def _impacts(traj: Trajectories, inlier: np.ndarray, side_window: int = SIDE_WINDOW):
    """Impacts (times, positions, table flags) where the flights on the two sides of a point
    disagree in velocity by more than the threshold, which is returned too (m/s)."""
    jump, usable, t_hit, p_hit, is_table, _ = _jumps(traj, inlier, side_window)
    threshold = max(IMPACT_MIN_JUMP_MPS, IMPACT_JUMP_SCALE * float(np.median(jump[usable])))
    # Non-maximum suppression over +-side_window samples: one impact per kink.
    is_peak = (jump > threshold) & _local_max(jump, side_window)
    n = jump.shape[0]
    k = max(MIN_IMPACT_COLUMNS, int(is_peak.sum(1).max(initial=0)))
    impact_t = np.full((n, k), np.nan)
    impact_p = np.full((n, k, 3), np.nan)
    impact_table = np.zeros((n, k), bool)
    rank = np.cumsum(is_peak, axis=1) - 1
    rows, cols = np.nonzero(is_peak)
    impact_t[rows, rank[rows, cols]] = t_hit[rows, cols]
    impact_p[rows, rank[rows, cols]] = p_hit[rows, cols]
    impact_table[rows, rank[rows, cols]] = is_table[rows, cols]
    return impact_t, impact_p, impact_table, threshold


def _side_windows(length: int, side_window: int):
    """(L, W) window members of each point's two sides: the left window ends at the point, the right
    one starts at the next sample (the pair is the point and the next inlier)."""
    left = np.arange(length)[:, None] - np.arange(side_window)[::-1]
    right = np.arange(length)[:, None] + 1 + np.arange(side_window)
    return left, right


def _jumps(traj: Trajectories, inlier: np.ndarray, side_window: int, windows=None):
    """Per point: the velocity jump (m/s) between quadratic fits of the `side_window` samples on its two
    sides, whether both fits stand, where and when the two flights meet (the impact's time, position,
    and whether the ball went down before and up after), and the fewer of the two sides' inlier counts.
    `windows`: the (left, right) members when not `_side_windows`' ((L, W) or per row (N, L, W))."""
    t, pos = traj.t_s, traj.pos_m
    n, length = t.shape
    w = inlier.astype(float)
    left, right = _side_windows(length, side_window) if windows is None else windows
    t_next = np.concatenate([t[:, 1:], t[:, -1:] + 1.0], axis=1)
    t_mid = 0.5 * (t + t_next)
    pl, vl, _, nl, okl = _window_fit(t, pos, w, left, t_mid, 2)
    # Recordings often stop a few frames after the bounce: three points define the rebound.
    pr, vr, _, nr, okr = _window_fit(t, pos, w, right, t_mid, 2, min_count=3)
    has_next = np.concatenate([traj.valid[:, 1:], np.zeros((n, 1), bool)], axis=1)
    usable = okl & okr & inlier & has_next
    jump = np.where(usable, np.linalg.norm(vr - vl, axis=-1), 0.0)
    # The kink lies between the last inlier of the left window and the first of the right one;
    # a fine grid search for where the two flights meet finds the impact time inside it.
    grid = np.linspace(0.0, 1.0, 33)
    tg = t[..., None] + (t_next - t)[..., None] * grid - t_mid[..., None]   # relative to t_mid
    # Second-order Taylor from the fits at t_mid is exact for the quadratic windows.
    acc_l = _window_acc(t, pos, w, left, t_mid)
    acc_r = _window_acc(t, pos, w, right, t_mid)
    gap = ((pl - pr)[..., None, :] + (vl - vr)[..., None, :] * tg[..., None]
           + 0.5 * (acc_l - acc_r)[..., None, :] * tg[..., None] ** 2)
    best = np.argmin(np.linalg.norm(gap, axis=-1), axis=-1)
    t_hit = np.take_along_axis(tg, best[..., None], -1)[..., 0]
    p_hit = 0.5 * (pl + pr + (vl + vr) * t_hit[..., None] + 0.5 * (acc_l + acc_r) * t_hit[..., None] ** 2)
    t_hit = t_hit + t_mid
    is_table = (vl[..., 2] < 0) & (vr[..., 2] > 0)
    return jump, usable, t_hit, p_hit, is_table, np.minimum(nl, nr)


def _window_acc(t, pos, w, index, t_eval):
    """The acceleration of `_window_fit`'s quadratic fits (index (L, W) or per row (N, L, W))."""
    length = t.shape[1]
    if index.ndim == 2:
        in_range = (index >= 0) & (index < length)
        idx = np.clip(index, 0, length - 1)
        tw, ww, pw = t[:, idx], w[:, idx] * in_range[None], pos[:, idx]
    else:
        n = t.shape[0]
        in_range = (index >= 0) & (index < length)
        flat = np.clip(index, 0, length - 1).reshape(n, -1)
        tw = np.take_along_axis(t, flat, 1).reshape(index.shape)
        ww = np.take_along_axis(w, flat, 1).reshape(index.shape) * in_range
        pw = np.take_along_axis(pos, flat[..., None], 1).reshape(index.shape + (3,))
    tau = (tw - t_eval[..., None]) / TIME_UNIT_S
    design = tau[..., None] ** np.arange(3)
    normal = np.einsum("nlwd,nlw,nlwe->nlde", design, ww, design) + 1e-9 * np.eye(3)
    normal = np.where((ww.sum(-1) >= 3)[..., None, None], normal, np.eye(3))
    rhs = np.einsum("nlwd,nlw,nlwk->nldk", design, ww, pw)
    coef = np.linalg.solve(normal, rhs)
    return 2.0 * coef[:, :, 2] / TIME_UNIT_S ** 2


def _within_flight(index: np.ndarray, flight: np.ndarray, member: np.ndarray) -> np.ndarray:
    """(L, W) window members -> (N, L, W): -1 (no member) where a sample is outside the row's range, of
    another flight than the window's point (`flight` (N, L)), or not a `member` (N, L) sample."""
    length = flight.shape[1]
    idx = np.clip(index, 0, length - 1)
    ok = ((index >= 0) & (index < length))[None] & (flight[:, idx] == flight[..., None]) & member[:, idx]
    return np.where(ok, index[None], -1)


def _fit_spread(t, pos, w, index, t_eval):
    """For the quadratic fits of `_window_fit` (index per row (N, L, W)): the variance of the fitted
    velocity at t_eval per unit noise variance ((s/m)^2 x m^2 = 1/s^2, inf where the fit does not stand)
    and the RMS of the fit's residuals over its members (3-D, 3 dof per axis removed; m)."""
    n, length = t.shape
    in_range = (index >= 0) & (index < length)
    flat = np.clip(index, 0, length - 1).reshape(n, -1)
    tw = np.take_along_axis(t, flat, 1).reshape(index.shape)
    pw = np.take_along_axis(pos, flat[..., None], 1).reshape(index.shape + (3,))
    ww = np.take_along_axis(w, flat, 1).reshape(index.shape) * in_range
    design = ((tw - t_eval[..., None]) / TIME_UNIT_S)[..., None] ** np.arange(3)
    count = ww.sum(-1)
    ok = count >= 4
    normal = np.einsum("nlwd,nlw,nlwe->nlde", design, ww, design) + 1e-9 * np.eye(3)
    normal = np.where(ok[..., None, None], normal, np.eye(3))
    coef = np.linalg.solve(normal, np.einsum("nlwd,nlw,nlwk->nldk", design, ww, pw))
    resid = np.einsum("nlwd,nldk->nlwk", design, coef) - pw
    rms = np.sqrt(np.einsum("nlw,nlwk->nl", ww, resid ** 2) / np.maximum(count - 3, 1))
    var = np.linalg.inv(normal)[..., 1, 1] / TIME_UNIT_S ** 2
    return np.where(ok, var, np.inf), np.where(ok, rms, np.inf)


def _noise(traj: Trajectories, inlier: np.ndarray, segment: np.ndarray):
    t, pos = traj.t_s, traj.pos_m
    length = t.shape[1]
    h = NOISE_HALF_WINDOW
    index = np.arange(length)[:, None] + np.arange(-h, h + 1)
    in_range = (index >= 0) & (index < length)
    idx = np.clip(index, 0, length - 1)
    same_flight = (segment[:, idx] == segment[..., None]) | ~inlier[:, idx]
    whole = in_range.all(-1)[None] & same_flight.all(-1)
    w = inlier.astype(float)
    fit, _, inv00, count, ok = _window_fit(t, pos, w, index, t, 3)
    eligible = inlier & whole & ok & (count >= 2 * h - 1)
    # The centre point is a member of its own fit: E[r^2] = sigma^2 (1 - leverage).
    leverage = inv00
    resid = (pos - fit) / np.sqrt(np.clip(1.0 - leverage, 1e-3, None))[..., None]
    r = resid[eligible]
    if len(r) < 20:
        return np.full(3, np.nan), float("nan"), int(len(r))
    mad = 1.4826 * np.median(np.abs(r), axis=0)
    keep = (np.abs(r) <= 5.0 * mad).all(-1)
    sigma = np.sqrt(np.mean(r[keep] ** 2, axis=0))
    return sigma, float(np.sqrt(np.sum(sigma ** 2))), int(keep.sum())


def segment(traj: Trajectories) -> Segmentation:
    """Inliers, impacts and flight segments of every trajectory, and the sensor noise floor."""
    inlier = _outliers(traj)
    # Noisy data make the two sides' velocities disagree everywhere: longer windows average the
    # noise down until a slow bounce stands out (rig_a's threshold is 3.5 m/s at the base window).
    # (Windows too long for the flights between impacts raise it again: the lowest one is kept.)
    best = None
    for side_window in IMPACT_SIDE_WINDOWS:
        found = _impacts(traj, inlier, side_window)
        if best is None or found[3] < best[3]:
            best = found
        if found[3] <= IMPACT_MAX_THRESHOLD_MPS:
            break
    impact_t, impact_p, impact_table, _ = best
    before = np.where(np.isnan(impact_t), np.inf, impact_t)
    seg = (traj.t_s[..., None] > before[:, None, :]).sum(-1)
    sigma, floor, n_noise = _noise(traj, inlier, seg)
    return Segmentation(inlier, seg, impact_t, impact_p, impact_table, sigma, floor, n_noise,
                        int((traj.valid & ~inlier).sum()))


BOUNCE_WINDOW_S = 0.1    # flight on each side of a table bounce used for its velocities
BOUNCE_FIT_TOLERANCE = 2.0   # x noise floor: RMS of a side's parabola fit for a usable reading


def bounce_velocities(traj: Trajectories, seg: Segmentation) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) velocities just before and just after each trajectory's first table bounce, from
    quadratic fits of the inliers within BOUNCE_WINDOW_S on each side (NaN where there is no table
    bounce, fewer than 4 points on a side, or a side's fit RMS above BOUNCE_FIT_TOLERANCE x the
    noise floor). After an earlier impact (a net hit) the reading is of the spin after it."""
    t_hit = seg.first_table_impact_t_s()
    first = np.argmax(np.where(seg.impact_is_table, seg.impact_t_s, np.inf) == t_hit[:, None], axis=1)
    vel = []
    for side in (0, 1):
        dt = traj.t_s - t_hit[:, None]
        near = -dt if side == 0 else dt
        w = (seg.inlier & (seg.segment == (first + side)[:, None]) & (near >= 0) & (near <= BOUNCE_WINDOW_S))
        w = w.astype(float)
        coef, rms = masked_quadratic(np.nan_to_num(dt) / TIME_UNIT_S, traj.pos_m, w)
        # A side that one parabola does not fit to the noise (another impact inside it that the
        # segmentation merged, a net graze) gives no reading.
        ok = (w.sum(1) >= 4) & np.isfinite(t_hit) & (rms <= BOUNCE_FIT_TOLERANCE * seg.noise_floor_m)
        vel.append(np.where(ok[:, None], coef[:, 1] / TIME_UNIT_S, np.nan))
    return vel[0], vel[1]


def bounce_spin(traj: Trajectories, seg: Segmentation, radius_m: float, inertia_factor: float,
                slip_scales=(1.0,), velocities=None) -> np.ndarray:
    """Spin before each trajectory's first table bounce read off the bounce itself, (N, S, 3) rad/s
    (NaN where there is no table bounce with enough flight on both sides).

    The tangential velocity change dv_t of a bounce on a surface with normal z points against the
    contact-point slip u = v_t - r (w x z) before it: rolling at the end gives u = -dv_t / alpha
    (alpha = k / (1 + k), I = k m r^2), a sliding bounce a larger |u| in the same direction
    (scales > 1). w x z = (w_y, -w_x, 0) then gives the spin's two table-parallel components; the
    third (about the normal) leaves no mark on the bounce and starts at 0. `velocities`: the
    (v_in, v_out) of bounce_velocities when the caller has them."""
    v_in, v_out = bounce_velocities(traj, seg) if velocities is None else velocities
    dv = v_out - v_in
    alpha = inertia_factor / (1.0 + inertia_factor)
    out = np.full((traj.n_trajectories, len(slip_scales), 3), np.nan)
    for s, scale in enumerate(slip_scales):
        u = -dv * scale / alpha
        out[:, s, 0] = (u[:, 1] - v_in[:, 1]) / radius_m
        out[:, s, 1] = (v_in[:, 0] - u[:, 0]) / radius_m
        out[:, s, 2] = np.where(np.isfinite(u[:, 0]), 0.0, np.nan)
    return out


def bounce_friction(traj: Trajectories, seg: Segmentation, quantile: float = 0.9, velocities=None) -> float:
    """A Coulomb friction coefficient read off the first table bounces: |dv_t| / (|v_n| + |v_n'|)
    is the friction of a sliding bounce and less for one that ends rolling, so a high quantile over
    the bounces estimates it (NaN without bounces). `velocities` as in bounce_spin."""
    v_in, v_out = bounce_velocities(traj, seg) if velocities is None else velocities
    ratio = np.linalg.norm((v_out - v_in)[:, :2], axis=1) / (np.abs(v_in[:, 2]) + np.abs(v_out[:, 2]))
    ratio = ratio[np.isfinite(ratio)]
    return float(np.quantile(ratio, quantile)) if len(ratio) else float("nan")


# ------------------------------------------------------------------ impacts the model cannot make

SURFACE_TOLERANCE_M = 0.05   # an impact this close to the table, net or floor is one of theirs


def table_impact_positions(seg: Segmentation) -> np.ndarray:
    """(M, 3) positions of all down-then-up impacts (the table bounce candidates)."""
    pts = seg.impact_pos_m[seg.impact_is_table]
    return pts[np.all(np.isfinite(pts), axis=1)]


def _bounce_plane(seg: Segmentation) -> np.ndarray:
    """(a, b, c): the plane z = a + b x + c y through the down-then-up impacts, robustly (the
    table as the data see it: a sensing error of height or tilt moves it, a paddle hit does not)."""
    r = C.BALL_RADIUS_M
    pts = table_impact_positions(seg)
    coef = np.array([r, 0.0, 0.0])
    if len(pts) < 3:
        return coef
    design = np.stack([np.ones(len(pts)), pts[:, 0], pts[:, 1]], 1)
    keep = np.abs(pts[:, 2] - np.median(pts[:, 2])) <= 2 * SURFACE_TOLERANCE_M
    for _ in range(3):
        if keep.sum() < 3:
            break
        coef = np.linalg.lstsq(design[keep], pts[keep, 2], rcond=None)[0]
        keep = np.abs(design @ coef - pts[:, 2]) <= SURFACE_TOLERANCE_M
    return coef


def modelled_impacts(seg: Segmentation) -> np.ndarray:
    """(N, K) bool: the impacts ttjax.ball simulates (world frame): a bounce on the table
    (down before, up after, the centre on the plane of the data's bounces, over the table), a net
    hit (at the net plane, below its top) or a floor hit. Anything else (a paddle or a hand, the
    launcher's mouth, the table's edge, a wall) is an impact the model has no surface for."""
    return np.isfinite(seg.impact_t_s) & _at_surface(seg.impact_pos_m, seg.impact_is_table, _bounce_plane(seg))


def _at_surface(p: np.ndarray, is_table: np.ndarray, plane) -> np.ndarray:
    """Impacts at (..., 3) positions that are the table's (down then up, on `plane`, over the table),
    the net's or the floor's (`modelled_impacts`)."""
    r, tol = C.BALL_RADIUS_M, SURFACE_TOLERANCE_M
    a, b, c = plane
    with np.errstate(invalid="ignore"):
        table = (is_table & (np.abs(p[..., 2] - (a + b * p[..., 0] + c * p[..., 1])) <= tol)
                 & (np.abs(p[..., 0]) <= C.TABLE_HALF_WIDTH_M + tol) & (np.abs(p[..., 1]) <= C.TABLE_HALF_LENGTH_M + tol))
        floor = np.abs(p[..., 2] - (C.FLOOR_Z_M + r)) <= tol
    return table | _near_net(p) | floor


def _near_net(p: np.ndarray) -> np.ndarray:
    """(...,) bool: (..., 3) centres within a radius (and the tolerance) of the net's plane, below its top."""
    tol = SURFACE_TOLERANCE_M
    with np.errstate(invalid="ignore"):
        return ((np.abs(p[..., 1]) <= C.BALL_RADIUS_M + tol) & (np.abs(p[..., 0]) <= C.NET_HALF_SPAN_M + tol)
                & (p[..., 2] <= C.NET_HEIGHT_M + tol))


WEAK_HIT_SIDE_WINDOW = 2 * SIDE_WINDOW   # samples per side: averages the noise down to find slow hits
WEAK_HIT_MIN_SIDE = 8    # inliers each side's fit needs (a shorter side's velocity is noise)...
WEAK_HIT_WHOLE_SIDE = WEAK_HIT_SIDE_WINDOW - 2   # ...and that the jumps setting a trajectory's scale have
# The weak-hit fits hold the samples of the point's own flight only (between the impacts the segmentation
# has), none within this many sample intervals of one (a detection during the contact, or one that the
# impact's estimated time put on the wrong side, belongs to neither flight). Fits that reached across a
# known impact saw its kink: a bounce showed as 1.5-3 m/s jumps up to a window from it (rig_a, the MPI
# throws, the cell), so the search ignored 1.25 windows after every impact, where the cell's racket
# touches come (0.1 s after the bounce), and those jumps raised a trajectory's median jump (its threshold).
KNOWN_IMPACT_GUARD = 1.0
# A kink is where two free flights meet: each side's parabola fits its samples to the noise (the bounce
# readings' test). A side holding another kink (an impact the set's search merged with a neighbour: a net
# hit 7 samples before the bounce) does not, and the jump beside such a kink (its side lobe, 0.05 s off)
# is no impact.
WEAK_HIT_FIT_TOLERANCE = BOUNCE_FIT_TOLERANCE    # x noise floor: RMS of each side's fit


@dataclasses.dataclass(frozen=True)
class UncutJumps:
    """Per point (N, L), over WEAK_HIT_SIDE_WINDOW-sample side windows inside the point's own flight
    (between the impacts the segmentation has, KNOWN_IMPACT_GUARD sample intervals clear of them):
    jump_mps: the velocity jump (0 where a side has fewer than WEAK_HIT_MIN_SIDE inliers); z: the jump
    over the spread unit noise gives it (the two fits' velocity variances from their samples' times, 1/s:
    z in m, comparable across side lengths; 0 where jump_mps is); whole: both sides hold
    WEAK_HIT_WHOLE_SIDE inliers or more;
    fit_rms_m: the worse side's fit RMS; t_s, pos_m, down_up: where and when the two flights meet and
    whether the ball went down before and up after."""

    jump_mps: np.ndarray
    z: np.ndarray
    whole: np.ndarray
    fit_rms_m: np.ndarray
    t_s: np.ndarray
    pos_m: np.ndarray
    down_up: np.ndarray


def uncut_jumps(traj: Trajectories, seg: Segmentation) -> UncutJumps:
    """The velocity jumps inside the flights `seg` cut the trajectories into (`UncutJumps`)."""
    w = WEAK_HIT_SIDE_WINDOW
    t = traj.t_s
    dt = np.nanmedian(np.where(traj.valid[:, 1:] & traj.valid[:, :-1], np.diff(t, axis=1), np.nan))
    with np.errstate(invalid="ignore"):
        near_known = (np.abs(t[..., None] - seg.impact_t_s[:, None, :]) < KNOWN_IMPACT_GUARD * dt).any(-1)
    windows = tuple(_within_flight(side, seg.segment, ~near_known) for side in _side_windows(t.shape[1], w))
    jump, usable, t_hit, p_hit, down_up, count = _jumps(traj, seg.inlier, w, windows)
    t_next = np.concatenate([t[:, 1:], t[:, -1:] + 1.0], axis=1)
    (var_l, rms_l), (var_r, rms_r) = (_fit_spread(t, traj.pos_m, seg.inlier.astype(float), side, 0.5 * (t + t_next))
                                      for side in windows)
    usable = usable & (count >= WEAK_HIT_MIN_SIDE)
    jump = np.where(usable, jump, 0.0)
    with np.errstate(invalid="ignore"):
        z = np.where(usable, jump / np.sqrt(var_l + var_r), 0.0)
    return UncutJumps(jump, z, usable & (count >= WEAK_HIT_WHOLE_SIDE), np.maximum(rms_l, rms_r), t_hit, p_hit,
                      down_up)


def weak_unmodelled_impacts(traj: Trajectories, seg: Segmentation) -> tuple[np.ndarray, np.ndarray]:
    """(N, L) bool, True at the point before the kink, and (N, L) the kink's time (s): impacts away from every
    modelled surface that the data set's one jump threshold missed, found against each trajectory's own
    threshold: a racket touching the ball softly (a 2-3 m/s jump, under the 3.65 m/s that 2 mm noise
    at 125 Hz sets for the whole set) turns a flight without a table, net or floor there. Such a
    flight, left whole, fits at 35-80 mm (the robot cell's recordings). A jump (`uncut_jumps`) is taken
    where, in units of its own noise, it exceeds IMPACT_JUMP_SCALE x the median over the trajectory's
    whole-sided points and is the largest within the window, exceeds IMPACT_MIN_JUMP_MPS, both sides fit
    to WEAK_HIT_FIT_TOLERANCE x the noise floor, and it is not at a surface (world frame)."""
    j = uncut_jumps(traj, seg)
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # a trajectory with no whole window: no threshold
        med = np.nan_to_num(np.nanmedian(np.where(j.whole, j.z, np.nan), axis=1), nan=np.inf)
    peak = ((j.z > IMPACT_JUMP_SCALE * med[:, None]) & _local_max(j.z, WEAK_HIT_SIDE_WINDOW)
            & (j.jump_mps > IMPACT_MIN_JUMP_MPS) & (j.fit_rms_m <= WEAK_HIT_FIT_TOLERANCE * seg.noise_floor_m))
    return peak & ~_at_surface(j.pos_m, j.down_up, _bounce_plane(seg)), j.t_s


def at_net(seg: Segmentation) -> np.ndarray:
    """(N, K) bool: impacts at the net (world frame): the centre within a radius (and the
    tolerance) of its plane, below its top. A net hit followed by a table bounce a few ms later
    shows as one impact there."""
    return np.isfinite(seg.impact_t_s) & _near_net(seg.impact_pos_m)


FREE_FLIGHT_MAX_AZ_MPS2 = -C.GRAVITY_MPS2 / 3   # a slow flight falling slower than this is not free...
FREE_FLIGHT_MAX_SPEED_MPS = 1.5                 # ...slow: under this (held, rolling, lying)
FREE_FLIGHT_MIN_POINTS = 8                      # inliers a flight segment needs to be judged


def _held(traj: Trajectories, seg: Segmentation) -> np.ndarray:
    """(N, L) bool: points of flight segments (between impacts) that are not in free flight: a
    parabola through the segment's inliers moves at under FREE_FLIGHT_MAX_SPEED_MPS and falls at
    under a third of gravity (a ball still in the hand, rolling or lying on the table). A fast
    ball may fall that slowly (backspin lift, drag on a steep descent: rig_a has throws at 6-8 m/s
    with a_z -2 to -3 m/s^2), a slow one cannot; segments too short to judge are taken as flying."""
    held = np.zeros(traj.valid.shape, bool)
    for k in range(seg.impact_t_s.shape[1] + 1):
        w = (seg.inlier & (seg.segment == k)).astype(float)
        enough = w.sum(1) >= FREE_FLIGHT_MIN_POINTS
        if not enough.any():
            continue
        t_ref = np.sum(w * traj.t_s, 1) / np.maximum(w.sum(1), 1)
        coef, _ = masked_quadratic((traj.t_s - t_ref[:, None]) / TIME_UNIT_S, traj.pos_m, w)
        a_z = 2.0 * coef[:, 2, 2] / TIME_UNIT_S ** 2
        speed = np.linalg.norm(coef[:, 1], axis=-1) / TIME_UNIT_S      # at the segment's mean time
        slow = enough & (a_z > FREE_FLIGHT_MAX_AZ_MPS2) & (speed < FREE_FLIGHT_MAX_SPEED_MPS)
        held |= slow[:, None] & (seg.segment == k) & traj.valid
    return held


TOSS_MAX_HORIZONTAL_MPS = 1.0    # a toss: one free flight moving under this along the table...
TOSS_MIN_RISE_MPS = 0.5          # ...that starts rising at least this fast (a serve's toss from the open palm)


def tosses(traj: Trajectories, seg: Segmentation) -> np.ndarray:
    """(N,) bool: trajectories that are a toss: one flight (no table, net or floor impact inside it), rising at
    its first detections and moving horizontally at under TOSS_MAX_HORIZONTAL_MPS (the parabola through its
    inliers; a piece cut before the serve's hit, so no impact the model has no surface for is inside either,
    but for the spurious kinks of a piece's last 2-3 samples).
    A serve's toss leaves the palm without spin (ITTF Handbook 2.6.2-2.6.3: projected near vertically,
    "without imparting spin"), and a slow flight shows none: the fit holds a toss's spin at 0 instead of
    reading one (on the synthetic play set a free spin fitted 25-196 rad/s on tosses without any)."""
    w = (seg.inlier & traj.valid).astype(float)
    t_ref = np.sum(w * traj.t_s, 1) / np.maximum(w.sum(1), 1)
    coef, _ = masked_quadratic((traj.t_s - t_ref[:, None]) / TIME_UNIT_S, traj.pos_m, w)
    vel = coef[:, 1] / TIME_UNIT_S
    acc_z = 2.0 * coef[:, 2, 2] / TIME_UNIT_S ** 2
    t_first = np.min(np.where(w > 0, traj.t_s, np.inf), axis=1)
    vz_first = vel[:, 2] + acc_z * (t_first - t_ref)
    one_flight = ~modelled_impacts(seg).any(1)
    return (one_flight & (w.sum(1) >= FREE_FLIGHT_MIN_POINTS) & (np.linalg.norm(vel[:, :2], axis=1) < TOSS_MAX_HORIZONTAL_MPS)
            & (vz_first > TOSS_MIN_RISE_MPS))


def impact_counts(seg: Segmentation) -> dict:
    """Every impact the segmentation found, by what it is (world frame): a table bounce, a net hit, a floor
    hit, or one the model has no surface for (`modelled_impacts`), and how many each trajectory has."""
    found = np.isfinite(seg.impact_t_s)
    modelled = modelled_impacts(seg)
    net = at_net(seg)
    r, tol = C.BALL_RADIUS_M, SURFACE_TOLERANCE_M
    with np.errstate(invalid="ignore"):
        floor = found & (np.abs(seg.impact_pos_m[..., 2] - (C.FLOOR_Z_M + r)) <= tol)
    table = modelled & ~net & ~floor & seg.impact_is_table
    per = found.sum(1)
    return {"found": int(found.sum()), "table_bounces": int(table.sum()), "net_hits": int(net.sum()),
            "floor_hits": int(floor.sum()), "no_surface": int((found & ~modelled).sum()),
            "most_in_one_trajectory": int(per.max(initial=0))}


def split_at_unmodelled(traj: Trajectories, seg: Segmentation, min_points: int = MIN_PIECE_POINTS):
    """Cut every trajectory at the impacts the model cannot make (`modelled_impacts`, and the weak ones:
    `weak_unmodelled_impacts`): each flight between two such cuts becomes a trajectory of its own (id
    "<id>/<k>", time from its own first detection), so one ball state and the simulated bounces describe each
    piece (any number of bounces and net hits stay inside it). Pieces with fewer than `min_points` inliers
    are dropped, and so are pieces whose every flight is not in free flight (`_held`: the ball in the hand
    before a throw). Returns (traj, seg (re-segmented), info dict: the counts of every impact and of the cuts
    and pieces, and `toss` (N,) bool over the pieces kept: the tosses among them, `tosses`).
    (The pieces are not cut again at the impacts their own segmentation finds: within the last 2-3 samples
    of a piece, where the right-hand fit has 3 points, noise makes kinks of 1.5-3 m/s that are none; cutting
    there again peeled 2-3 real samples off the piece per pass.)"""
    info = {"unmodelled_impacts": 0, "trajectories_cut": 0, "weak_unmodelled_impacts": 0, "impacts": impact_counts(seg),
            "pieces_dropped": 0, "points_dropped": 0, "pieces_not_in_free_flight": 0, "points_not_in_free_flight": 0}
    out = _split_once(traj, seg, min_points, info)
    if out is not None:
        traj, seg = out
    toss = tosses(traj, seg)
    info.update(pieces=traj.n_trajectories, tosses=int(toss.sum()), toss=toss)
    return traj, seg, info


def _split_once(traj: Trajectories, seg: Segmentation, min_points: int, info: dict):
    """split_at_unmodelled's cut: (traj, seg) of the pieces, the counts added to `info`; None where there is
    nothing to cut or drop."""
    cut = np.isfinite(seg.impact_t_s) & ~modelled_impacts(seg)
    weak, weak_t = weak_unmodelled_impacts(traj, seg)
    held = _held(traj, seg)
    if not cut.any() and not weak.any() and not held.any():
        return None
    info["unmodelled_impacts"] += int(cut.sum() + weak.sum())
    info["weak_unmodelled_impacts"] += int(weak.sum())
    info["trajectories_cut"] += int((cut.any(1) | weak.any(1)).sum())
    pieces = []                                   # (row, point mask, id) per kept piece
    for i in range(traj.n_trajectories):          # host-side bookkeeping, once per data set
        edges = np.sort(np.concatenate([seg.impact_t_s[i][cut[i]], weak_t[i][weak[i]]]))
        piece_of = np.searchsorted(edges, traj.t_s[i], side="right")
        own = [(piece_of == k) & traj.valid[i] for k in range(len(edges) + 1)]
        for k, mask in enumerate(own):
            judged = mask & seg.inlier[i]
            if judged.sum() >= min_points and held[i][judged].all():
                info["pieces_not_in_free_flight"] += 1
                info["points_not_in_free_flight"] += int(mask.sum())
            elif judged.sum() >= min_points:
                pieces.append((i, mask, f"{traj.traj_id[i]}/{k}" if len(own) > 1 else traj.traj_id[i]))
            elif mask.any():
                info["pieces_dropped"] += 1
                info["points_dropped"] += int(mask.sum())
    if not pieces:
        raise InputError(f"no flight of {min_points} or more detections in free flight is left after cutting at "
                         f"the impacts the model cannot make", file=traj.source)
    out = traj.pieces(pieces)
    return out, segment(out)
