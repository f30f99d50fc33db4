"""The safety layer: turns the policy's 8 joint-velocity commands into commands the robot
may execute (seed 000 D.1), as one pure function that numpy can run as well as JAX.

What `safety_layer(limits, q, qd_prev_cmd, qd_cmd, dt_s)` guarantees, for q inside
[q_min, q_max] and a = qdd_max, d = distance from q to the limit a joint moves toward:
  1. |qd| <= qd_max.
  2. q + qd dt_s stays inside [q_min, q_max] (the command step cannot cross a limit).
  3. Braking: toward a limit, |qd| <= sqrt((a dt/2)^2 + 2 a d) - a dt/2 <= sqrt(2 a d): the
     discrete-time braking bound, so decelerating at a per step stops the joint at the limit
     (with d updated by qd dt each step this bound is exactly self-consistent).
  4. Acceleration: |qd - qd_prev_cmd| <= a dt_s, unless 2-3 or 5 force a larger change.
     2-3 never do when qd_prev_cmd was this layer's output and the joint moved by
     qd_prev_cmd dt_s since (the braking bound shrinks by at most a dt per step).
  5. Table: the one-step kinematic prediction q + qd dt_s never puts the blade (a disc of
     `paddle_radius_m`, thickness 2 `paddle_half_thickness_m`) over the table footprint
     (inflated by the blade radius) with its lowest point below `table_clearance_m`; if it is
     already there, it may not go lower. Enforced by scaling the whole command by the largest
     of TABLE_VETO_SCALES that passes (scale 0 always passes); scaling toward zero keeps 1-3.
     This is the only rule allowed to override 4 (a hard stop beats a table strike).
Not guaranteed: anything the servo's lag adds beyond the one-step prediction, the net
(unreachable: the arm base stands >= 1.5 m behind it and reaches ~1 m), self-collision.
"""

from __future__ import annotations

import jax.numpy as jnp

from ttjax.robot.model import chain_paddle_pose, paddle_lowest_z

# Descending candidate scales for the table veto; a fixed list keeps the layer branch-free.
TABLE_VETO_SCALES = (1.0, 0.75, 0.5, 0.25, 0.0)


def braking_speed(qdd_max, dist, dt_s, xp=jnp):
    """Largest speed (>= 0) from which braking at qdd_max per step of dt_s stops within dist."""
    half = 0.5 * qdd_max * dt_s
    return xp.sqrt(half * half + 2.0 * qdd_max * xp.maximum(dist, 0.0)) - half


def joint_bounds(limits, q, dt_s, xp=jnp):
    """Per-joint (lo, hi) velocity bounds from rules 1-3 (lo <= 0 <= hi)."""
    d_up = xp.maximum(limits.q_max - q, 0.0)
    d_lo = xp.maximum(q - limits.q_min, 0.0)
    hi = xp.minimum(xp.minimum(limits.qd_max, braking_speed(limits.qdd_max, d_up, dt_s, xp)), d_up / dt_s)
    lo = -xp.minimum(xp.minimum(limits.qd_max, braking_speed(limits.qdd_max, d_lo, dt_s, xp)), d_lo / dt_s)
    return lo, hi


def _over_table(limits, pos, xp):
    reach = limits.paddle_radius_m
    return (xp.abs(pos[0]) <= limits.table_half_extent_m[0] + reach) & \
        (xp.abs(pos[1]) <= limits.table_half_extent_m[1] + reach)


def table_scale(limits, q, qd, dt_s, xp=jnp):
    """Largest scale in TABLE_VETO_SCALES for which q + scale qd dt_s obeys rule 5."""
    pos, rot = chain_paddle_pose(limits.chain, q, xp)
    z_now = paddle_lowest_z(limits, pos, rot, xp)
    over_now = _over_table(limits, pos, xp)
    best = xp.asarray(0.0)
    # Reverse order so the largest passing scale is written last.
    for scale in TABLE_VETO_SCALES[::-1]:
        pos_n, rot_n = chain_paddle_pose(limits.chain, q + scale * qd * dt_s, xp)
        z_next = paddle_lowest_z(limits, pos_n, rot_n, xp)
        ok = (~_over_table(limits, pos_n, xp)) | (z_next >= limits.table_clearance_m) | \
            (over_now & (z_next >= z_now))
        best = xp.where(ok, scale, best)
    return best


def safety_layer_with_scale(limits, q, qd_prev_cmd, qd_cmd, dt_s, xp=jnp):
    """`safety_layer` plus the table-veto scale applied (1 = no veto), for env metrics."""
    qd = xp.clip(qd_cmd, -limits.qd_max, limits.qd_max)
    step = limits.qdd_max * dt_s
    qd = xp.clip(qd, qd_prev_cmd - step, qd_prev_cmd + step)
    lo, hi = joint_bounds(limits, q, dt_s, xp)
    qd = xp.clip(qd, lo, hi)
    scale = table_scale(limits, q, qd, dt_s, xp)
    return qd * scale, scale


def safety_layer(limits, q, qd_prev_cmd, qd_cmd, dt_s, xp=jnp):
    """Safe joint-velocity command (8,) for the policy's qd_cmd; see the module docstring
    for exactly what is guaranteed. `xp=numpy` runs it without JAX (the exporter)."""
    return safety_layer_with_scale(limits, q, qd_prev_cmd, qd_cmd, dt_s, xp)[0]
