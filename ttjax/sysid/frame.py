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


def to_world(traj: Trajectories, seg: S.Segmentation):
    """Rotate about z so play runs toward -y (the robot end), put the table surface at z = 0 and
    along the table: the net at the data's net hits where they show it, else the median bounce in
    the middle of the robot half, moved where that puts a bounce off the table or the net across a
    flight (serves bounce on both halves: _clear_placement). Returns (traj, seg, description)."""
    hits = S.table_impact_positions(seg)
    if len(hits) < 3:
        raise InputError(f"--frame auto needs table bounces to find the table plane; found {len(hits)}",
                         file=traj.source)
    table_z = float(np.median(hits[:, 2]) - C.BALL_RADIUS_M)
    valid = traj.valid
    k = np.argmax(np.cumsum(valid, 1) >= 2, axis=1)
    first, last = traj.pos_m[:, 0], traj.pos_m[np.arange(len(k)), valid.sum(1) - 1]
    direction = np.median(last[:, :2] - first[:, :2], axis=0)
    heading = math.atan2(direction[1], direction[0])
    yaw = -math.pi / 2 - heading
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    centre = rot @ np.median(hits, axis=0)
    offset = np.array([-centre[0], -C.TABLE_HALF_LENGTH_M / 2 - centre[1], -table_z])
    info = {"yaw_deg": math.degrees(yaw), "table_height_in_data_m": table_z,
            "note": "x/y offset and yaw are not observable from ball flight and bounces on the table plane"}
    net_y = _net_hits_y(traj.transformed(rot, offset), seg, rot, offset)
    if net_y is not None:
        # The data show where the net is: the ball's centre one radius short of it when it hits.
        offset[1] += C.BALL_RADIUS_M - net_y
        info["net_from_hits"] = True
        info["note"] = ("yaw is not observable from ball flight and bounces on the table plane; the net (y) "
                        "is placed at the data's net hits")
    else:
        placed = rot @ hits.T + offset[:, None]
        on_plane = np.abs(placed[2] - C.BALL_RADIUS_M) <= ON_TABLE_TOLERANCE_M
        shift = _clear_placement(traj.transformed(rot, offset), seg.inlier, placed[:, on_plane])
        if shift:
            # The median bounce in the middle of the robot half put bounces off the table or the net
            # across a flight (serves bounce on both halves): moved to where neither happens.
            offset[1] += shift
            info["moved_along_table_m"] = shift
    moved = traj.transformed(rot, offset)
    info["offset_m"] = offset.tolist()
    return moved, S.segment(moved), info


NET_HIT_WINDOW_S = 0.05       # flight on each side of an impact that gives its velocities
MIN_NET_HITS = 2              # net hits needed (within NET_HIT_SPREAD_M of their median) to place the net
NET_HIT_SPREAD_M = 0.05


def _net_hits_y(traj: Trajectories, seg: S.Segmentation, rot: np.ndarray, offset: np.ndarray) -> float | None:
    """Median y (m, in `traj`'s frame, play toward -y; `seg` is of the data before `rot`, `offset`
    moved them there) of the trajectories' net hits, or None where the data show too few. A
    trajectory's first impact that turns its flight back along y (toward the thrower, at under half
    the speed) is a hit on the net, the one surface across the line of play. Where the data show
    none, the net's place along the table is not observable."""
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
        if vy_before < -1.0 and 0.0 < vy_after < 0.5 * abs(vy_before):
            ys.append(float((rot @ seg.impact_pos_m[i, 0] + offset)[1]))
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
