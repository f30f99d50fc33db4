"""Numpy port of the safety layer (`ttjax.robot.safety`) with its limits, for the robot runtime.

Same rules, same order, same arithmetic (velocity, acceleration, position with braking
distance, the one-step table veto by the plain-array kinematic chain), batched over leading
axes, with no jax or ttjax import so a runtime can check its own port against it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# The table veto's iteration count and aim come from the manifest (`safety.table_scale_iters`,
# `safety.table_scale_aim_m`), which the exporter writes from ttjax.robot.safety: no copy here.


@dataclass(frozen=True)
class Chain:
    """World -> paddle serial chain (`ttjax.robot.limits.KinematicChain` as numpy arrays)."""

    joint_pos: np.ndarray       # (J, 3) m, in the previous joint frame
    joint_rot: np.ndarray       # (J, 3, 3)
    joint_axis: np.ndarray      # (J, 3) unit, in the joint's own frame
    joint_is_slide: np.ndarray  # (J,) bool
    paddle_pos: np.ndarray      # (3,) m, in the last joint's frame
    paddle_rot: np.ndarray      # (3, 3)


@dataclass(frozen=True)
class Limits:
    """Joint limits (m, rad; m/s, rad/s; m/s^2, rad/s^2) and the table-veto geometry (m)."""

    q_min: np.ndarray
    q_max: np.ndarray
    qd_max: np.ndarray
    qdd_max: np.ndarray
    chain: Chain | None = None
    paddle_radius_m: float = 0.0
    paddle_half_thickness_m: float = 0.0
    table_clearance_m: float = 0.0
    table_brake_mps2: float = 1.0
    table_half_extent_m: np.ndarray = field(default_factory=lambda: np.zeros(2))
    table_scale_iters: int | None = None     # the manifest's; required with a chain
    table_scale_aim_m: float | None = None


def braking_speed(qdd_max, dist, dt_s):
    """Largest speed (>= 0) from which braking at qdd_max per step of dt_s stops within dist."""
    half = 0.5 * qdd_max * dt_s
    return np.sqrt(half * half + 2.0 * qdd_max * np.maximum(dist, 0.0)) - half


def joint_bounds(limits: Limits, q, dt_s):
    """Per-joint (lo, hi) velocity bounds of the speed, position and braking rules."""
    d_up = np.maximum(limits.q_max - q, 0.0)
    d_lo = np.maximum(q - limits.q_min, 0.0)
    hi = np.minimum(np.minimum(limits.qd_max, braking_speed(limits.qdd_max, d_up, dt_s)), d_up / dt_s)
    lo = -np.minimum(np.minimum(limits.qd_max, braking_speed(limits.qdd_max, d_lo, dt_s)), d_lo / dt_s)
    return lo, hi


def _axis_angle(axis, angle):
    """Rodrigues' rotation about unit `axis` (3,) by `angle` (...,) -> (..., 3, 3)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    s, c = np.sin(angle)[..., None, None], np.cos(angle)[..., None, None]
    return np.eye(3) + s * k + (1.0 - c) * (k @ k)


def paddle_pose(chain: Chain, q):
    """Paddle centre (..., 3) and rotation (..., 3, 3) for joint vectors q (..., J)."""
    batch = q.shape[:-1]
    pos = np.zeros(batch + (3,))
    rot = np.broadcast_to(np.eye(3), batch + (3, 3)).copy()
    for i in range(q.shape[-1]):
        pos = pos + np.einsum("...ij,j->...i", rot, chain.joint_pos[i])
        rot = rot @ chain.joint_rot[i]
        if chain.joint_is_slide[i]:
            pos = pos + np.einsum("...ij,j->...i", rot, chain.joint_axis[i]) * q[..., i, None]
        else:
            rot = rot @ _axis_angle(chain.joint_axis[i], q[..., i])
    return pos + np.einsum("...ij,j->...i", rot, chain.paddle_pos), rot @ chain.paddle_rot


def paddle_lowest_z(limits: Limits, pos, rot):
    """Height (m) of the blade's lowest point (a disc with normal rot[:, 2])."""
    n_z = rot[..., 2, 2]
    return (pos[..., 2] - limits.paddle_radius_m * np.sqrt(np.maximum(1.0 - n_z * n_z, 0.0))
            - limits.paddle_half_thickness_m * np.abs(n_z))


def _over_table(limits: Limits, pos):
    reach = limits.paddle_radius_m
    return ((np.abs(pos[..., 0]) <= limits.table_half_extent_m[0] + reach)
            & (np.abs(pos[..., 1]) <= limits.table_half_extent_m[1] + reach))


def _lowest_z(limits: Limits, q):
    pos, rot = paddle_pose(limits.chain, q)
    return paddle_lowest_z(limits, pos, rot), _over_table(limits, pos)


def table_scale(limits: Limits, q, qd, dt_s):
    """Scale in [0, 1] of the whole command so the blade's lowest point h drops by at most the
    braking step toward the clearance height (regula falsi from the feasible scale 0)."""
    if limits.chain is None:
        return np.ones(q.shape[:-1])
    if limits.table_scale_iters is None or limits.table_scale_aim_m is None:
        raise ValueError("Limits with a chain need table_scale_iters and table_scale_aim_m (the manifest's safety section)")
    h_now, over_now = _lowest_z(limits, q)
    gap = np.maximum(h_now - limits.table_clearance_m, 0.0)
    drop = np.minimum(braking_speed(limits.table_brake_mps2, gap, dt_s) * dt_s, gap)
    h_floor = h_now - drop
    h_full, over_full = _lowest_z(limits, q + qd * dt_s)
    constrained = over_now | over_full
    edge_strike = (~over_now) & over_full & (h_now < limits.table_clearance_m)
    g0, g_full = drop, h_full - h_floor
    aim = 0.5 * np.minimum(g0, limits.table_scale_aim_m)
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(g_full >= 0.0, 1.0, (g0 - aim) / np.maximum(g0 - g_full, 1e-9))
        for _ in range(limits.table_scale_iters):
            h_s, _ = _lowest_z(limits, q + scale[..., None] * qd * dt_s)
            g_s = h_s - h_floor
            scale = np.where(g_s >= 0.0, scale, scale * (g0 - aim) / np.maximum(g0 - g_s, 1e-9))
    h_s, _ = _lowest_z(limits, q + scale[..., None] * qd * dt_s)
    scale = np.where(h_s - h_floor >= 0.0, scale, 0.0)
    scale = np.where(constrained, scale, 1.0)
    return np.where(edge_strike, 0.0, scale)


def safety_layer_with_scale(limits: Limits, q, qd_prev_cmd, qd_cmd, dt_s):
    """`safety_layer` plus the table-veto scale it applied (1 = no veto)."""
    q, qd_prev_cmd, qd_cmd = (np.asarray(a, np.float64) for a in (q, qd_prev_cmd, qd_cmd))
    qd = np.clip(qd_cmd, -limits.qd_max, limits.qd_max)
    step = limits.qdd_max * dt_s
    qd = np.clip(qd, qd_prev_cmd - step, qd_prev_cmd + step)
    lo, hi = joint_bounds(limits, q, dt_s)
    qd = np.clip(qd, lo, hi)
    scale = table_scale(limits, q, qd, dt_s)
    return qd * scale[..., None], scale


def safety_layer(limits: Limits, q, qd_prev_cmd, qd_cmd, dt_s):
    """Safe joint-velocity command (..., J) for the policy's qd_cmd (see ttjax.robot.safety)."""
    return safety_layer_with_scale(limits, q, qd_prev_cmd, qd_cmd, dt_s)[0]


def limits_from_manifest(lim: dict, safety: dict) -> Limits:
    """`Limits` from the manifest's `limits` and `safety` sections."""
    a = lambda v: np.asarray(v, np.float64)  # noqa: E731
    chain = None
    if safety.get("chain") is not None:
        c = safety["chain"]
        chain = Chain(a(c["joint_pos"]), a(c["joint_rot"]), a(c["joint_axis"]),
                      np.asarray(c["joint_is_slide"], bool), a(c["paddle_pos"]), a(c["paddle_rot"]))
    return Limits(a(lim["q_min"]), a(lim["q_max"]), a(lim["qd_max"]), a(lim["qdd_max"]), chain,
                  float(safety.get("paddle_radius_m", 0.0)), float(safety.get("paddle_half_thickness_m", 0.0)),
                  float(safety.get("table_clearance_m", 0.0)), float(safety.get("table_brake_mps2", 1.0)),
                  a(safety.get("table_half_extent_m", [0.0, 0.0])),
                  int(safety["table_scale_iters"]), float(safety["table_scale_aim_m"]))
