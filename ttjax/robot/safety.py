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
  5. Table: let h be the height of the blade's lowest point (a disc of `paddle_radius_m`,
     thickness 2 `paddle_half_thickness_m`) and "over" mean its centre is within the table
     footprint inflated by the blade radius. If the paddle is over the table now or after the
     step, the one-step kinematic prediction q + qd dt_s satisfies
     h_next >= h - min(braking_speed(table_brake_mps2, h - clearance) dt, h - clearance),
     so h never goes below `table_clearance_m` (and never lower if it already is); entering
     the footprint from outside while below the clearance height is stopped (scale 0).
     Enforced by scaling the whole command by one factor in [0, 1] (scaling toward zero keeps
     1-3). This is the only rule allowed to override 4 (a hard stop beats a table strike);
     the braking makes such stops gradual except at the table's edge.
Not guaranteed: anything the servo's lag adds beyond the one-step prediction, the net
(unreachable: the arm base stands >= 1.5 m behind it and reaches ~1 m), self-collision.
"""

from __future__ import annotations

import jax.numpy as jnp

from ttjax.robot.model import chain_paddle_pose, paddle_lowest_z

# Fixed iteration count keeps the layer branch-free (and identical in numpy).
TABLE_SCALE_ITERS = 3
TABLE_SCALE_AIM_M = 2e-4  # aim this far inside the allowed drop (numerical margin, not physics)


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


def _lowest_z(limits, q, xp):
    pos, rot = chain_paddle_pose(limits.chain, q, xp)
    return paddle_lowest_z(limits, pos, rot, xp), _over_table(limits, pos, xp)


def table_scale(limits, q, qd, dt_s, xp=jnp):
    """Scale in [0, 1] for the whole command so that q + scale qd dt_s obeys rule 5.

    The blade's lowest point h may drop by at most the braking step toward the clearance
    height (the joint rule 3 applied to h with `table_brake_mps2`), so a paddle approaching
    the table slows down smoothly instead of stopping dead. h is nonlinear in the scale:
    TABLE_SCALE_ITERS regula-falsi steps from the always-feasible scale 0 find the scale,
    and a final check falls back to 0 if the last one still fails.
    """
    h_now, over_now = _lowest_z(limits, q, xp)
    gap = xp.maximum(h_now - limits.table_clearance_m, 0.0)
    drop = xp.minimum(braking_speed(limits.table_brake_mps2, gap, dt_s, xp) * dt_s, gap)
    h_floor = h_now - drop
    h_full, over_full = _lowest_z(limits, q + qd * dt_s, xp)
    constrained = over_now | over_full
    # Entering the footprint from beside/behind the table below the clearance height is
    # a strike on the table's edge: stop.
    edge_strike = (~over_now) & over_full & (h_now < limits.table_clearance_m)
    g0, g_full = drop, h_full - h_floor  # g(s) = h(s) - h_floor; g(0) = drop >= 0
    # Aim at g = aim > 0, not at the boundary, so the final check is not decided by rounding
    # (and numpy in float64 agrees with JAX in float32).
    aim = 0.5 * xp.minimum(g0, TABLE_SCALE_AIM_M)
    scale = xp.where(g_full >= 0.0, 1.0, (g0 - aim) / xp.maximum(g0 - g_full, 1e-9))
    for _ in range(TABLE_SCALE_ITERS):
        h_s, _ = _lowest_z(limits, q + scale * qd * dt_s, xp)
        g_s = h_s - h_floor
        scale = xp.where(g_s >= 0.0, scale, scale * (g0 - aim) / xp.maximum(g0 - g_s, 1e-9))
    h_s, _ = _lowest_z(limits, q + scale * qd * dt_s, xp)
    scale = xp.where(h_s - h_floor >= 0.0, scale, 0.0)
    scale = xp.where(constrained, scale, 1.0)
    return xp.where(edge_strike, 0.0, scale)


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
