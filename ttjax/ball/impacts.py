"""Instantaneous impacts of the ball with the table, net, floor and a moving paddle:
normal restitution plus Coulomb friction coupling spin and tangential slip (Nakashima et al.)."""

from __future__ import annotations

import jax.numpy as jnp

from ttjax.ball.params import shell_inertia_factor
from ttjax.ball.state import BallModel, BallParams, BallState, Paddle
from ttjax.ball.terms import safe_norm

_TINY = 1e-12
# Speed-dependent table restitution (a sysid candidate, `params.extra`): e(v_n) = e0 - k (v_n - V_REF)
# with v_n the approach speed; e0 = table_restitution is the value at V_REF, a typical bounce.
TABLE_RESTITUTION_SLOPE = "table_restitution_slope_s_per_m"
TABLE_RESTITUTION_REF_MPS = 3.0
# Tangential restitution of the table (a sysid candidate, `params.extra`): see `collide`'s grip.
TABLE_GRIP = "table_tangential_restitution"
# Offset of the table's normal force ahead of the ball's centre (a sysid candidate, `params.extra`):
# see `collide`'s offset_m.
TABLE_NORMAL_OFFSET = "table_normal_offset_m"
# Tilt of the table's effective contact normal at a bounce (a sysid latent, `params.extra`): 2 angles
# (rad) about x and about y, n = (a_y, -a_x, 1) / |...|. A ball that is not quite round, its seam, a
# table's surface unevenness turn each bounce's normal a little; the sysid fit reads one per flight.
TABLE_NORMAL_TILT = "table_normal_tilt_rad"
# A change of the table's normal restitution at a bounce (a sysid latent, `params.extra`): added to the
# law's e (a ball's own shell, where on it the bounce falls); one per flight, with the normal's tilt.
TABLE_RESTITUTION_KICK = "table_restitution_kick"
# Its spread over bounces (1 value) where a fitted model found the rebound's speed not to repeat.
TABLE_RESTITUTION_SCATTER = "table_restitution_scatter"
# A change of the ball's spin at a table bounce beyond the contact law's (a sysid latent, `params.extra`):
# 3 components (rad/s, world frame) added to the spin each table bounce leaves with. The spin a ball
# takes from a contact depends on where its seam and the table's surface meet it; the sysid fit reads
# one per flight where the flight after the bounce shows it.
TABLE_SPIN_KICK = "table_spin_kick_radps"
# The spread of that kick over bounces (3 values, rad/s) where a fitted model found the bounce's spin
# not to repeat: the envs draw each episode's kick from it (`params.extra`).
TABLE_SPIN_SCATTER = "table_spin_scatter_radps"
# The spread of that tilt over bounces (2 values, rad: about x and about y) where a fitted model found
# the bounce not to repeat: the envs draw each episode's tilt from it (`params.extra`).
TABLE_NORMAL_SCATTER = "table_normal_scatter_rad"
# A bounce that does not repeat, as a fitted model carries it: (per-bounce latent key, the key of its
# spread over bounces, size). The sysid fit reads the latents; the envs draw them from the spreads.
BOUNCE_SCATTER_KEYS = ((TABLE_NORMAL_TILT, TABLE_NORMAL_SCATTER, 2), (TABLE_RESTITUTION_KICK, TABLE_RESTITUTION_SCATTER, 1),
                       (TABLE_SPIN_KICK, TABLE_SPIN_SCATTER, 3))
# Below this tangential speed (m/s) the offset's direction fades out with the speed (a ball dropped
# straight down deforms symmetrically).
_OFFSET_TAPER_MPS = 0.1


def table_restitution(params: BallParams, approach_mps):
    """The table's normal restitution for a bounce approaching at `approach_mps` (>= 0): the
    constant `table_restitution`, or, when `params.extra` carries TABLE_RESTITUTION_SLOPE (s/m),
    linear in the approach speed about TABLE_RESTITUTION_REF_MPS and clipped to [0, 1]; a bounce's own
    change `params.extra[TABLE_RESTITUTION_KICK]` (a sysid latent, the envs' scatter) is added, clipped again."""
    slope = params.extra.get(TABLE_RESTITUTION_SLOPE)
    kick = params.extra.get(TABLE_RESTITUTION_KICK)
    e = params.table_restitution
    if slope is not None:
        e = jnp.clip(e - slope * (approach_mps - TABLE_RESTITUTION_REF_MPS), 0.0, 1.0)
    if kick is not None:
        e = jnp.clip(e + kick, 0.0, 1.0)
    return e


def collide(vel, spin, normal, surface_vel, restitution, friction, radius_m, inertia_factor=None, grip=0.0,
            offset_m=0.0):
    """Impact of a thin-shell ball on a surface with outward unit `normal` (toward the ball).

    Normal: the relative normal velocity is reversed and scaled by `restitution`.
    Tangential: the friction impulse opposes the contact-point slip u = v_t - r (w x n);
    per unit mass it is mu (1 + e) |v_n| (sliding) capped at the value that brings the slip
    to zero (rolling), alpha_roll |u| with alpha_roll = k / (1 + k) for I = k m r^2 (0.4 for
    the shell). This is Nakashima et al.'s table model written for any normal and any
    moving surface. `grip` e_t in [-1, 1] is a tangential restitution (Garwin; Cross 2002,
    "Grip-slip behavior of a bouncing ball"): an elastic contact that grips stores tangential
    strain and gives it back, so a bounce that reaches rolling overshoots it, the slip reversed
    to -e_t u (e_t < 0: it stops short of rolling); the cap becomes (1 + e_t) alpha_roll |u|
    (e_t = 0: Nakashima's rolling).
    `offset_m` D is the distance the normal force acts ahead of the ball's centre along its
    tangential motion (a deforming contact: Cross 2005, "Bounce of a spinning ball near normal
    incidence"): its angular impulse D J_n opposes the rolling spin friction gives and adds
    D J_n / (k r) to the slip friction works against: a sliding bounce takes the same speed and
    leaves with less spin than a rigid shell's, a rolling one takes more speed than the rigid cap
    (D = 0: the rigid contact).
    Does nothing unless the ball approaches the surface. Returns (vel, spin)."""
    k = shell_inertia_factor() if inertia_factor is None else inertia_factor
    alpha_roll = k / (1.0 + k)
    v_rel = vel - surface_vel
    v_n = jnp.sum(v_rel * normal, axis=-1, keepdims=True)
    v_t = v_rel - v_n * normal
    approach = jnp.maximum(-v_n, 0.0)
    # The normal force's torque about the centre, per unit mass: (D t) x (J_n n), t the direction of
    # the centre's tangential motion; the spin it adds moves the contact point along t.
    # (A Python 0, the rigid contact of envs and paddles, traces nothing.)
    spin_in = spin
    if not (isinstance(offset_m, (int, float)) and offset_m == 0):
        ahead = v_t / jnp.maximum(safe_norm(v_t, keepdims=True), _OFFSET_TAPER_MPS)
        spin = spin + offset_m * (1.0 + restitution) * approach * jnp.cross(ahead, normal) / (k * radius_m ** 2)
    slip = v_t - radius_m * jnp.cross(spin, normal)
    slip_speed = safe_norm(slip, keepdims=True)
    dv_t = jnp.minimum(friction * (1.0 + restitution) * approach,
                       (1.0 + jnp.clip(grip, -1.0, 1.0)) * alpha_roll * slip_speed)
    slip_dir = slip / jnp.maximum(slip_speed, _TINY)
    impulse_t = dv_t * slip_dir                      # tangential velocity change is -impulse_t
    new_vel = vel - (1.0 + restitution) * v_n * normal - impulse_t
    new_spin = spin + jnp.cross(normal, impulse_t) / (k * radius_m)
    hit = v_n < 0
    return jnp.where(hit, new_vel, vel), jnp.where(hit, new_spin, spin_in)


def _z_up(state: BallState):
    return jnp.zeros_like(state.pos).at[..., 2].set(1.0)


def table_normal(params: BallParams, state: BallState):
    """The table's contact normal at a bounce: +z, turned by `params.extra[TABLE_NORMAL_TILT]` (angles
    about x and y, rad; per ball where the params are batched) where present."""
    tilt = params.extra.get(TABLE_NORMAL_TILT)
    if tilt is None:
        return _z_up(state)
    tilt = jnp.asarray(tilt, state.pos.dtype)
    n = jnp.stack([tilt[..., 1], -tilt[..., 0], jnp.ones_like(tilt[..., 0])], axis=-1)
    return jnp.broadcast_to(n / safe_norm(n, keepdims=True), state.pos.shape)


def table_spin_kick(params: BallParams, state: BallState):
    """The spin (rad/s, world frame) a table bounce adds beyond the contact law: `params.extra
    [TABLE_SPIN_KICK]` (per ball where the params are batched), or None where absent."""
    kick = params.extra.get(TABLE_SPIN_KICK)
    return None if kick is None else jnp.broadcast_to(jnp.asarray(kick, state.spin.dtype), state.spin.shape)


def table_contact(model: BallModel, params: BallParams):
    """(friction, grip, normal offset m) of a table bounce: for 'coulomb' the Coulomb friction, the
    tangential restitution `params.extra[TABLE_GRIP]` and the normal force's offset
    `params.extra[TABLE_NORMAL_OFFSET]` (0 where absent), for 'restitution' all zero."""
    if model.table_impact != "coulomb":
        return jnp.zeros_like(params.table_friction), 0.0, 0.0
    return params.table_friction, params.extra.get(TABLE_GRIP, 0.0), params.extra.get(TABLE_NORMAL_OFFSET, 0.0)


def table_impact(model: BallModel, params: BallParams, state: BallState) -> BallState:
    """The table bounce alone (no position check): 'restitution' reverses v_z scaled by e;
    'coulomb' adds the friction coupling of `collide` (with the tangential restitution
    `params.extra[TABLE_GRIP]` and the normal force's offset `params.extra[TABLE_NORMAL_OFFSET]`
    where present); the normal is `table_normal`'s, and `table_spin_kick` is added to the spin it leaves with."""
    friction, grip, offset = table_contact(model, params)
    normal = table_normal(params, state)
    e = table_restitution(params, jnp.maximum(-jnp.sum(state.vel * normal, axis=-1, keepdims=True), 0.0))
    vel, spin = collide(state.vel, state.spin, normal, jnp.zeros_like(state.vel), e, friction,
                        params.radius_m, grip=grip, offset_m=offset)
    kick = table_spin_kick(params, state)
    if kick is not None:
        spin = jnp.where(jnp.sum(state.vel * normal, axis=-1, keepdims=True) < 0, spin + kick, spin)
    return state.replace(vel=vel, spin=spin)


def floor_impact(params: BallParams, state: BallState) -> BallState:
    vel, spin = collide(state.vel, state.spin, _z_up(state), jnp.zeros_like(state.vel),
                        params.floor_restitution, params.floor_friction, params.radius_m)
    return state.replace(vel=vel, spin=spin)


def net_impact(params: BallParams, state: BallState) -> BallState:
    """The net as a frictionless vertical plane y = 0: v_y reversed and scaled by
    net_restitution, facing the side the ball is on."""
    side = jnp.where(state.pos[..., 1:2] >= 0, 1.0, -1.0)
    normal = jnp.zeros_like(state.pos).at[..., 1:2].set(side)
    vel, spin = collide(state.vel, state.spin, normal, jnp.zeros_like(state.vel),
                        params.net_restitution, jnp.zeros_like(params.net_restitution),
                        params.radius_m)
    return state.replace(vel=vel, spin=spin)


def paddle_face_normal(paddle: Paddle, pos) -> jnp.ndarray:
    """Outward normal of the face the ball centre `pos` is in front of."""
    n = paddle.rot[..., :, 2]
    side = jnp.where(jnp.sum((pos - paddle.pos) * n, axis=-1, keepdims=True) >= 0, 1.0, -1.0)
    return side * n


def paddle_impact(params: BallParams, state: BallState, paddle: Paddle) -> BallState:
    """Impact on the paddle face the ball is in front of, with `paddle` at the moment of
    contact: restitution and friction act on the velocity relative to the blade surface
    point under the ball, v_p + w_p x (c - p)."""
    normal = paddle_face_normal(paddle, state.pos)
    contact = state.pos - params.radius_m * normal
    surface_vel = paddle.vel + jnp.cross(paddle.ang_vel, contact - paddle.pos)
    vel, spin = collide(state.vel, state.spin, normal, surface_vel, params.paddle_restitution,
                        params.paddle_friction, params.radius_m)
    return state.replace(vel=vel, spin=spin)
