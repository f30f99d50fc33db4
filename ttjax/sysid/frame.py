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
    the median bounce in the middle of the robot half. Returns (traj, seg, description)."""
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
    moved = traj.transformed(rot, offset)
    info = {"yaw_deg": math.degrees(yaw), "offset_m": offset.tolist(), "table_height_in_data_m": table_z,
            "note": "x/y offset and yaw are not observable from ball flight and bounces on the table plane"}
    return moved, S.segment(moved), info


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
