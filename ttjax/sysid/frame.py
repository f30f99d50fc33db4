"""Data in another lab's frame to the world frame: table plane from the bounces, direction of play
from the flights; and the check that refuses data whose bounces are not on the table.

The fit refines what this cannot see exactly (height, tilt) as sensing effects; in-plane
offset and yaw are invisible to ball physics on an infinite table, so a rough placement is enough.
"""

from __future__ import annotations

import math

import numpy as np

from ttjax import constants as C
from ttjax.errors import InputError
from ttjax.sysid import segment as S
from ttjax.sysid.io import Trajectories

ON_TABLE_TOLERANCE_M = 0.05
MIN_ON_TABLE_FRACTION = 0.5


GRAVITY_KEEP_DEG = 15.0       # the data's z is taken for up where the flights' gravity is within this of it
GRAVITY_MIN_MPS2, GRAVITY_MAX_MPS2 = 5.0, 15.0   # a flight segment's acceleration read as (mostly) gravity
FLIGHT_MIN_POINTS = 8         # inliers a flight segment needs to give a velocity and an acceleration
ONE_WAY_FRACTION = 0.9        # flights this one-sided along the axis of play go one way (a launcher's)
ONE_WAY_AGREE_DEG = 20.0      # ...and their median travel, within this of the axis, gives the heading
NO_BOUNCE_CLEARANCE_M = 0.1   # with no table bounce in view: the lowest detection this far above the net's top


def _flight_fits(traj: Trajectories, seg: S.Segmentation):
    """Per flight segment (between impacts) of FLIGHT_MIN_POINTS inliers or more: the parabola's velocity at
    the segment's mean time (M, 3), its acceleration (M, 3) and its inlier count (M,)."""
    vel, acc, count = [], [], []
    for k in range(seg.impact_t_s.shape[1] + 1):
        w = (seg.inlier & traj.valid & (seg.segment == k)).astype(float)
        ok = w.sum(1) >= FLIGHT_MIN_POINTS
        if not ok.any():
            continue
        t_ref = np.sum(w * traj.t_s, 1) / np.maximum(w.sum(1), 1)
        coef, _ = S.masked_quadratic((traj.t_s - t_ref[:, None]) / S.TIME_UNIT_S, traj.pos_m, w)
        vel.append(coef[ok, 1] / S.TIME_UNIT_S)
        acc.append(2.0 * coef[ok, 2] / S.TIME_UNIT_S ** 2)
        count.append(w.sum(1)[ok])
    if not vel:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0)
    return np.concatenate(vel), np.concatenate(acc), np.concatenate(count)


def _up_rotation(vel: np.ndarray, acc: np.ndarray):
    """(3, 3) rotation that turns gravity as the flights show it to -z, or None where that is within
    GRAVITY_KEEP_DEG of -z already (the data's z is kept; the fit's table_tilt refines a small tilt) or the
    data show too few flights. Each segment's acceleration is gravity plus a drag along its velocity plus a
    lift across it: gravity is the g that leaves the segments' accelerations least off it across their
    velocities (sum_i P_i (a_i - g) = 0, P_i the projection across v_i), so drag, one way in a launcher's
    throws (3-4 m/s^2 along them: 20 deg off the vertical in a plain mean), drops out; a lift common to the
    throws (backspin) still tilts it by up to ~10 deg, hence the wide keep angle."""
    mag = np.linalg.norm(acc, axis=1)
    ok = (mag >= GRAVITY_MIN_MPS2) & (mag <= GRAVITY_MAX_MPS2) & (np.linalg.norm(vel, axis=1) > 0.5)
    if ok.sum() < 3:
        return None
    v = vel[ok] / np.linalg.norm(vel[ok], axis=1, keepdims=True)
    proj = np.eye(3)[None] - v[:, :, None] * v[:, None, :]
    lhs = proj.sum(0)
    if np.linalg.cond(lhs) > 1e6:                  # every flight along one line: no reading
        return None
    down = np.linalg.solve(lhs, np.einsum("mij,mj->i", proj, acc[ok]))
    down = down / np.linalg.norm(down)
    cos = float(np.clip(-down[2], -1.0, 1.0))
    if math.degrees(math.acos(cos)) <= GRAVITY_KEEP_DEG:
        return None
    axis = np.cross(down, [0.0, 0.0, -1.0])
    if np.linalg.norm(axis) < 1e-9:                  # upside down: half a turn about x
        return np.diag([1.0, -1.0, -1.0])
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    sin = math.sqrt(max(0.0, 1.0 - cos * cos))
    return np.eye(3) + sin * k + (1.0 - cos) * k @ k


def _heading(traj: Trajectories, vel: np.ndarray, count: np.ndarray) -> tuple[float, bool]:
    """The direction of play (rad, in the data's x-y plane) and whether the flights go one way. The axis is
    the principal axis of the flight segments' horizontal velocities (weighted by their inliers): an axis,
    so flights both ways agree on it. Where they go one way (ONE_WAY_FRACTION of the weight on one side)
    and the trajectories' median travel (last minus first detection) lies within ONE_WAY_AGREE_DEG of the
    axis, that travel gives the heading (what it did before the axis: launcher throws keep their frame);
    otherwise the axis, pointing the way most of the flights go."""
    valid = traj.valid
    first, last = traj.pos_m[:, 0], traj.pos_m[np.arange(traj.n_trajectories), valid.sum(1) - 1]
    travel = np.median(last[:, :2] - first[:, :2], axis=0)
    vh = vel[:, :2]
    if len(vh) < 2:
        return math.atan2(travel[1], travel[0]), True
    _, vecs = np.linalg.eigh(np.einsum("m,mi,mj->ij", count, vh, vh))
    axis = vecs[:, -1]
    forward = float(np.sum(count * (vh @ axis > 0)) / np.sum(count))
    axis = axis if forward >= 0.5 else -axis
    one_way = max(forward, 1.0 - forward) >= ONE_WAY_FRACTION
    norm = np.linalg.norm(travel)
    if one_way and norm > 0 and math.degrees(math.acos(min(1.0, float(travel @ axis) / norm))) <= ONE_WAY_AGREE_DEG:
        return math.atan2(travel[1], travel[0]), True
    return math.atan2(axis[1], axis[0]), one_way


def _bounce_hits(traj: Trajectories, seg: S.Segmentation) -> np.ndarray:
    """(M, 3) the table bounce candidates (segment.table_impact_positions) that keep the ball's direction
    along the table: a down-then-up impact after which the horizontal velocity turns back (a stroke that
    lifts a falling ball) is a racket's, not the table's. Impacts whose sides give no velocity are kept."""
    keep = np.ones(seg.impact_t_s.shape, bool)
    for k in range(seg.impact_t_s.shape[1]):
        t_k = seg.impact_t_s[:, k:k + 1]
        if not np.isfinite(t_k).any():
            continue
        v = []
        for side in (k, k + 1):
            with np.errstate(invalid="ignore"):
                w = seg.inlier & traj.valid & (seg.segment == side) & (np.abs(traj.t_s - t_k) <= NET_HIT_WINDOW_S)
            coef, _ = S.masked_quadratic(np.nan_to_num(traj.t_s - t_k) / S.TIME_UNIT_S, traj.pos_m, w.astype(float))
            v.append(np.where((w.sum(1) >= 4)[:, None], coef[:, 1, :2], np.nan))
        with np.errstate(invalid="ignore"):
            keep[:, k] = ~(np.sum(v[0] * v[1], axis=1) < 0)
    pts = seg.impact_pos_m[seg.impact_is_table & keep]
    return pts[np.all(np.isfinite(pts), axis=1)]


def to_world(traj: Trajectories, seg: S.Segmentation):
    """Bring data in a lab's frame to the world frame: gravity gives z (the flights' median acceleration;
    the data's z is kept where it is within GRAVITY_KEEP_DEG of it), the principal axis of the flights gives
    y (_heading: flights both ways agree), play runs toward -y (the robot end) for most of them; the table
    surface at z = 0 from the bounces (those that keep the ball's direction: _bounce_hits), and along the
    table the net at the data's net hits where they show it, else (flights one way) the median bounce in
    the middle of the robot half or (both ways) the middle of the bounces' span, moved where that puts a
    bounce off the table or the net across a flight (serves bounce on both halves: _clear_placement).
    With no table bounce in view the table goes under the flights (_no_bounce_frame). Returns
    (traj, seg, description)."""
    vel, acc, count = _flight_fits(traj, seg)
    up = _up_rotation(vel, acc)
    info = {}
    if up is not None:
        traj = traj.transformed(up, np.zeros(3))
        seg = S.segment(traj)
        vel, acc, count = _flight_fits(traj, seg)
        info["gravity_rotation"] = up.tolist()
    heading, one_way = _heading(traj, vel, count)
    yaw = -math.pi / 2 - heading
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    info.update({"yaw_deg": math.degrees(yaw), "flights_one_way": one_way})
    hits = _bounce_hits(traj, seg)
    if len(hits) < 3:
        offset = _no_bounce_frame(traj, seg, rot, info)
    else:
        offset = _bounce_frame(traj, seg, rot, hits, one_way, info)
    moved = traj.transformed(rot, offset)
    info["offset_m"] = offset.tolist()
    if up is not None:                                  # the whole transform from the data's frame
        info["rotation"] = (rot @ up).tolist()
    return moved, S.segment(moved), info


def _no_bounce_frame(traj: Trajectories, seg: S.Segmentation, rot: np.ndarray, info: dict) -> np.ndarray:
    """Offset with no table bounce in view: nothing shows the table, so it goes under the flights (the
    lowest inlier NO_BOUNCE_CLEARANCE_M above the net's top, the inliers' median over the table's centre),
    where the model's ball meets no surface while the data show it flying."""
    p = traj.pos_m[seg.inlier & traj.valid] @ rot.T
    if not len(p):
        raise InputError("--frame auto found no detection in free flight", file=traj.source)
    centre = np.median(p, axis=0)
    info["no_bounce_in_view"] = True
    info["table_height_in_data_m"] = None
    info["note"] = ("no table bounce in view: the table is put under the flights (the lowest detection "
                    f"{NO_BOUNCE_CLEARANCE_M:g} m above the net's top); its height, yaw and offset are not observable")
    return np.array([-centre[0], -centre[1], C.NET_HEIGHT_M + C.BALL_RADIUS_M + NO_BOUNCE_CLEARANCE_M - p[:, 2].min()])


def _bounce_frame(traj: Trajectories, seg: S.Segmentation, rot: np.ndarray, hits: np.ndarray, one_way: bool,
                  info: dict) -> np.ndarray:
    """Offset from the table bounces `hits` (data frame): their median height on the table plane, x to their
    median, and along the table the net from net hits, else the bounces' placement cleared (_clear_placement)."""
    table_z = float(np.median(hits[:, 2]) - C.BALL_RADIUS_M)
    centre = rot @ np.median(hits, axis=0)
    if one_way:
        along = -C.TABLE_HALF_LENGTH_M / 2 - centre[1]
    else:
        # Flights both ways bounce on both halves: the middle of the bounces' span over the net.
        placed = hits @ rot.T
        on_plane = np.abs(placed[:, 2] - np.median(placed[:, 2])) <= ON_TABLE_TOLERANCE_M
        y = placed[on_plane, 1]
        along = -0.5 * (float(y.min()) + float(y.max()))
    offset = np.array([-centre[0], along, -table_z])
    info.update({"table_height_in_data_m": table_z,
                 "note": "x/y offset and yaw are not observable from ball flight and bounces on the table plane"})
    net_y = _net_hits_y(traj.transformed(rot, offset), seg, rot, offset)
    if net_y is not None:
        # The data show where the net is (the ball's centre one radius short of it when it hits).
        offset[1] -= net_y
        info["net_from_hits"] = True
        info["note"] = ("yaw is not observable from ball flight and bounces on the table plane; the net (y) "
                        "is placed at the data's net hits")
    else:
        moved = rot @ hits.T + offset[:, None]
        on_plane = np.abs(moved[2] - C.BALL_RADIUS_M) <= ON_TABLE_TOLERANCE_M
        shift = _clear_placement(traj.transformed(rot, offset), seg.inlier, moved[:, on_plane])
        if shift:
            # The placement put bounces off the table or the net across a flight (serves bounce on both
            # halves): moved to where neither happens.
            offset[1] += shift
            info["moved_along_table_m"] = shift
    return offset


NET_HIT_WINDOW_S = 0.05       # flight on each side of an impact that gives its velocities
MIN_NET_HITS = 2              # net hits needed (within NET_HIT_SPREAD_M of their median) to place the net
NET_HIT_SPREAD_M = 0.05


def _net_hits_y(traj: Trajectories, seg: S.Segmentation, rot: np.ndarray, offset: np.ndarray) -> float | None:
    """The net's y (m, in `traj`'s frame; `seg` is of the data before `rot`, `offset` moved them there) from
    the trajectories' net hits, or None where the data show too few. A trajectory's first impact that turns
    its flight back along y (toward where it came from, at under half the speed) is a hit on the net, the one
    surface across the line of play; the ball's centre is then one radius short of the net. Where the data
    show none, the net's place along the table is not observable."""
    ys = []
    for i in range(traj.n_trajectories):
        t_hit = seg.impact_t_s[i, 0]
        if not np.isfinite(t_hit):
            continue
        ok = seg.inlier[i] & traj.valid[i]
        t, y = traj.t_s[i][ok], traj.pos_m[i][ok, 1]
        before = (t < t_hit) & (t > t_hit - NET_HIT_WINDOW_S)
        after = (t > t_hit) & (t < t_hit + NET_HIT_WINDOW_S)
        if before.sum() < 3 or after.sum() < 3:
            continue
        vy_before = np.polyfit(t[before], y[before], 1)[0]
        vy_after = np.polyfit(t[after], y[after], 1)[0]
        if abs(vy_before) > 1.0 and vy_before * vy_after < 0 and abs(vy_after) < 0.5 * abs(vy_before):
            # coming from +y (vy < 0) the centre is a radius on the +y side of the net
            ys.append(float((rot @ seg.impact_pos_m[i, 0] + offset)[1]) + math.copysign(C.BALL_RADIUS_M, vy_before))
    if len(ys) < MIN_NET_HITS:
        return None
    med = float(np.median(ys))
    close = np.abs(np.asarray(ys) - med) <= NET_HIT_SPREAD_M
    return float(np.median(np.asarray(ys)[close])) if close.sum() >= MIN_NET_HITS else None


PLACEMENT_STEP_M = 0.005      # grid of shifts along the table searched by _clear_placement


def _clear_placement(traj: Trajectories, inlier: np.ndarray, hits: np.ndarray) -> float:
    """Shift along y (m) to add to `traj` (world-like frame, net at y = 0; `hits` (3, M) its table
    bounces) so that every bounce is on the table and no flight passes the net below its top: 0
    where the placement already does both; else the middle of the span of such shifts nearest to 0
    (the net midway in the window the flights leave it); 0 where no shift does both."""
    r = C.BALL_RADIUS_M
    ok = inlier & traj.valid
    p = traj.pos_m
    low = ok & (p[..., 2] < C.NET_HEIGHT_M + r) & (np.abs(p[..., 0]) < C.NET_HALF_SPAN_M + r)
    # A net at y (before the shift) meets a flight that is low there: within a radius of a low
    # sample, or between two successive low samples.
    lo = [p[..., 1][low] - r]
    hi = [p[..., 1][low] + r]
    for i in range(traj.n_trajectories):
        k = np.flatnonzero(ok[i])
        pair = low[i, k[:-1]] & low[i, k[1:]]
        ya, yb = p[i, k[:-1], 1][pair], p[i, k[1:], 1][pair]
        lo.append(np.minimum(ya, yb) - r)
        hi.append(np.maximum(ya, yb) + r)
    lo, hi = np.concatenate(lo), np.concatenate(hi)
    shifts = np.arange(-C.TABLE_LENGTH_M, C.TABLE_LENGTH_M + PLACEMENT_STEP_M / 2, PLACEMENT_STEP_M)
    on_table = ((hits[1].min() + shifts >= -C.TABLE_HALF_LENGTH_M) & (hits[1].max() + shifts <= C.TABLE_HALF_LENGTH_M)
                if hits.shape[1] else np.ones(len(shifts), bool))
    net_y = -shifts                                  # where the net sits in `traj`'s frame for each shift
    blocked = np.zeros(len(shifts), bool)
    for a in range(0, len(lo), 4096):
        blocked |= np.any((net_y[:, None] >= lo[None, a:a + 4096]) & (net_y[:, None] <= hi[None, a:a + 4096]), axis=1)
    good = on_table & ~blocked
    zero = int(np.argmin(np.abs(shifts)))
    if good[zero] or not good.any():
        return 0.0
    # The run of good shifts nearest to 0, and its middle.
    nearest = int(np.flatnonzero(good)[np.argmin(np.abs(shifts[good]))])
    a = b = nearest
    while a > 0 and good[a - 1]:
        a -= 1
    while b < len(good) - 1 and good[b + 1]:
        b += 1
    return float(0.5 * (shifts[a] + shifts[b]))


def check_world(traj: Trajectories, seg: S.Segmentation, file: str) -> None:
    """Refuse data whose table bounces are not on the world-frame table (wrong frame or units)."""
    hits = S.table_impact_positions(seg)
    if len(hits) == 0:
        return
    on = ((np.abs(hits[:, 0]) <= C.TABLE_HALF_WIDTH_M + ON_TABLE_TOLERANCE_M)
          & (np.abs(hits[:, 1]) <= C.TABLE_HALF_LENGTH_M + ON_TABLE_TOLERANCE_M)
          & (np.abs(hits[:, 2] - C.BALL_RADIUS_M) <= ON_TABLE_TOLERANCE_M))
    if on.mean() < MIN_ON_TABLE_FRACTION:
        med = np.median(hits, axis=0)
        raise InputError(f"only {on.mean():.0%} of {len(hits)} bounces are on the world-frame table (median bounce "
                         f"at x={med[0]:.3f}, y={med[1]:.3f}, z={med[2]:.3f} m; the ball centre should be at "
                         f"z={C.BALL_RADIUS_M} m): pass --frame auto or --transform", file=file)
