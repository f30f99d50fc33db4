"""One ball step with every impact (table, net, floor, paddle) found at its time of contact
inside the step, and `rollout`, a `lax.scan` of steps. Single ball; batch with `jax.vmap`.

Within a (sub-)step the ball path is the quadratic x + v t + a t^2 / 2 with a taken at the
start, which is exactly the i-S2R update and within O(jerk dt^3) of RK4. Contact times are
roots of the signed gap along that path: closed-form for the planes (table, floor, net) and
bracketed bisection for the moving, rotating paddle. The ball is flown to the earliest
contact, the impact applied, and the rest of the step continues, up to
`model.max_impacts_per_step` contacts."""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ttjax import constants as C
from ttjax import rotation
from ttjax.batching import batched_like
from ttjax.ball.events import StepEvents
from ttjax.ball.impacts import collide, table_contact, table_normal, table_restitution, table_spin_kick
from ttjax.ball.integrators import fly
from ttjax.ball.state import BallModel, BallParams, BallState, Paddle
from ttjax.ball.terms import derivatives, safe_norm

_TINY = 1e-12
_INF = jnp.inf
# Paddle contact search: samples bracket the first crossing (a ball that passes the whole
# blade within the step still flips the gap's sign, so it is always bracketed); safeguarded
# Newton steps then find the root inside the bracket.
_PADDLE_SAMPLES = 4
_PADDLE_NEWTON_STEPS = 3


def first_fall_time(g0, g1, g2, t_max, max_depth):
    """Earliest t in [0, t_max] at which the gap g(t) = g0 + g1 t + g2 t^2 falls through 0
    (inf if none). A ball already overlapping by less than `max_depth` (-max_depth < g0 <= 0)
    and approaching (g1 < 0) touches at t = 0."""
    disc = g1 * g1 - 4.0 * g2 * g0
    sq = jnp.sqrt(jnp.maximum(disc, _TINY))
    # Numerically stable pair of roots (no cancellation between g1 and sqrt(disc)).
    q = -0.5 * (g1 + jnp.where(g1 >= 0, sq, -sq))
    roots = (q / jnp.where(jnp.abs(g2) > _TINY, g2, _TINY),
             g0 / jnp.where(jnp.abs(q) > _TINY, q, _TINY))
    best = jnp.asarray(_INF, g0.dtype)
    for t in roots:
        ok = (disc >= 0) & (t >= 0) & (t <= t_max) & (g1 + 2.0 * g2 * t < 0)
        best = jnp.where(ok, jnp.minimum(best, t), best)
    immediate = (g0 <= 0) & (g0 > -max_depth) & (g1 < 0)
    return jnp.where(immediate, jnp.zeros_like(best), best)


def _along(x, v, a, t):
    return x + v * t + 0.5 * a * t * t


def rotate(vec, ang_vel, t):
    """`vec` (..., 3) rotated by the constant angular velocity `ang_vel` over time t (Rodrigues)."""
    rate = safe_norm(ang_vel)
    axis = ang_vel / rate
    return rotation.rotate_vector(vec, axis, rate * t)


def paddle_at(paddle: Paddle, t) -> Paddle:
    """The paddle after moving rigidly for t seconds with its (held) linear and angular velocity."""
    rot = rotate(paddle.rot.T, paddle.ang_vel, t).T
    return paddle.replace(pos=paddle.pos + paddle.vel * t, rot=rot)


def _paddle_contact_time(params, paddle, t0, x, v, a, t_max):
    """Earliest t in [0, t_max] at which the ball touches either face of the blade disc,
    the paddle being at time t0 + t of the step; inf if none."""
    reach = params.radius_m + paddle.half_thickness_m
    start = paddle_at(paddle, t0)
    side = jnp.where(jnp.dot(start.rot[:, 2], x - start.pos) >= 0, 1.0, -1.0)

    def gap(t):
        n = rotate(paddle.rot[:, 2], paddle.ang_vel, t0 + t)
        rel = _along(x, v, a, t) - (paddle.pos + paddle.vel * (t0 + t))
        d = jnp.dot(n, rel)
        return side * d - reach, jnp.dot(rel, rel) - d * d

    g0, radial2_0 = gap(jnp.zeros_like(t_max))
    _, dg0 = jax.jvp(lambda t: gap(t)[0], (jnp.zeros_like(t_max),), (jnp.ones_like(t_max),))
    immediate = (g0 <= 0) & (dg0 < 0) & (radial2_0 <= paddle.radius_m ** 2)

    taus = t_max * jnp.arange(1, _PADDLE_SAMPLES + 1, dtype=t_max.dtype) / _PADDLE_SAMPLES
    g_samples = jax.vmap(lambda t: gap(t)[0])(taus)
    below = g_samples <= 0
    first = jnp.argmax(below)
    bracketed = (g0 > 0) & jnp.any(below)
    lo = jnp.where(first == 0, 0.0, taus[jnp.maximum(first - 1, 0)])
    g_lo = jnp.where(first == 0, g0, g_samples[jnp.maximum(first - 1, 0)])
    hi, g_hi = taus[first], g_samples[first]

    def gap_and_slope(t):
        return jax.jvp(lambda t: gap(t)[0], (t,), (jnp.ones_like(t),))

    # The gap is nearly linear over a step (the relative motion is), so a secant start and
    # Newton steps kept inside the bracket (bisection when one would leave it) converge in
    # a few iterations where plain bisection needs ~20.
    t = lo + (hi - lo) * g_lo / jnp.maximum(g_lo - g_hi, _TINY)
    for _ in range(_PADDLE_NEWTON_STEPS):
        g, dg = gap_and_slope(t)
        lo, hi = jnp.where(g > 0, t, lo), jnp.where(g > 0, hi, t)
        t_newton = t - g / jnp.where(jnp.abs(dg) > _TINY, dg, -_TINY)
        t = jnp.where((t_newton > lo) & (t_newton < hi), t_newton, 0.5 * (lo + hi))
    t, lo, hi = (jax.lax.stop_gradient(a) for a in (t, lo, hi))
    # One more Newton step outside stop_gradient: it carries the implicit-function
    # derivative dt/dtheta = -dg/dtheta / g' into jax.grad.
    g, dg = gap_and_slope(t)
    t_hit = jnp.clip(t - g / jnp.where(jnp.abs(dg) > _TINY, dg, -_TINY), lo, hi)
    in_disc = gap(t_hit)[1] <= paddle.radius_m ** 2
    t_hit = jnp.where(bracketed & in_disc, t_hit, _INF)
    return jnp.where(immediate, jnp.zeros_like(t_hit), t_hit)


def _segment(model, params, state, t0, dt, paddle, ev: StepEvents):
    """Fly from t0 to the earliest contact in [t0, dt] (or to dt), apply that impact."""
    remaining = dt - t0
    acc, _ = derivatives(model, params, state)
    x, v, a = state.pos, state.vel, acc
    r = params.radius_m

    t_table = first_fall_time(x[2] - r, v[2], 0.5 * a[2], remaining, r)
    p_table = _along(x, v, a, jnp.where(jnp.isfinite(t_table), t_table, 0.0))
    over_table = (jnp.abs(p_table[0]) <= C.TABLE_HALF_WIDTH_M) & (jnp.abs(p_table[1]) <= C.TABLE_HALF_LENGTH_M)
    t_table = jnp.where(over_table, t_table, _INF)

    floor_z = C.FLOOR_Z_M + r
    t_floor = first_fall_time(x[2] - floor_z, v[2], 0.5 * a[2], remaining, r)

    side_y = jnp.where(x[1] >= 0, 1.0, -1.0)
    t_net = first_fall_time(side_y * x[1] - r, side_y * v[1], 0.5 * side_y * a[1], remaining, r)
    p_net = _along(x, v, a, jnp.where(jnp.isfinite(t_net), t_net, 0.0))
    in_net = (jnp.abs(p_net[0]) <= C.NET_HALF_SPAN_M) & (p_net[2] <= C.NET_HEIGHT_M) & (p_net[2] > -r)
    t_net = jnp.where(in_net, t_net, _INF)

    t_paddle = _INF if paddle is None else _paddle_contact_time(params, paddle, t0, x, v, a, remaining)

    t_hit = jnp.minimum(jnp.minimum(t_table, t_floor), jnp.minimum(t_net, t_paddle))
    hit = t_hit <= remaining
    tau = jnp.where(hit, t_hit, remaining)
    flown = fly(model, params, state, tau)

    # Which surface, in a fixed priority for exact ties.
    is_table = hit & (t_table == t_hit)
    is_floor = hit & ~is_table & (t_floor == t_hit)
    is_net = hit & ~is_table & ~is_floor & (t_net == t_hit)
    is_paddle = hit & ~is_table & ~is_floor & ~is_net

    # One impact per pass: pick the surface's normal, velocity and coefficients, then a
    # single `collide` (compiles to a third of three separate impacts).
    # The ball is first put exactly on the surface (RK4 departs from the quadratic path by
    # O(jerk tau^3), ~10 um at 13 ms), so the next search starts from zero gap.
    zeros = jnp.zeros_like(x)
    z_up = zeros.at[2].set(1.0)
    table_mu, table_grip, table_offset = table_contact(model, params)
    table_n = table_normal(params, flown)       # +z, or a bounce's own tilt (a sysid latent, the envs' scatter)
    normal = jnp.where(is_net, zeros.at[1].set(side_y), jnp.where(is_table, table_n, z_up))
    restitution = jnp.where(is_table, table_restitution(params, jnp.maximum(-jnp.dot(flown.vel, table_n), 0.0)),
                            jnp.where(is_floor, params.floor_restitution, params.net_restitution))
    friction = jnp.where(is_table, table_mu, jnp.where(is_floor, params.floor_friction, 0.0))
    grip = jnp.where(is_table, table_grip, 0.0)
    # The offset acts on table contacts only; a Python 0 (no offset in the model) stays one, so
    # collide traces nothing for it.
    offset = 0.0 if isinstance(table_offset, (int, float)) and table_offset == 0 else \
        jnp.where(is_table, table_offset, 0.0)
    pos = flown.pos
    pos = jnp.where(is_table, pos.at[2].set(r), pos)
    pos = jnp.where(is_floor, pos.at[2].set(floor_z), pos)
    pos = jnp.where(is_net, pos.at[1].set(side_y * r), pos)
    surface_vel = zeros
    if paddle is not None:
        pad = paddle_at(paddle, t0 + tau)
        n = pad.rot[:, 2]
        d = jnp.dot(n, flown.pos - pad.pos)
        face = jnp.where(d >= 0, 1.0, -1.0) * n
        on_face = flown.pos + (r + pad.half_thickness_m - jnp.abs(d)) * face
        pos = jnp.where(is_paddle, on_face, pos)
        normal = jnp.where(is_paddle, face, normal)
        contact = on_face - r * face
        surface_vel = jnp.where(is_paddle, pad.vel + jnp.cross(pad.ang_vel, contact - pad.pos), surface_vel)
        restitution = jnp.where(is_paddle, params.paddle_restitution, restitution)
        friction = jnp.where(is_paddle, params.paddle_friction, friction)
    vel, spin = collide(flown.vel, flown.spin, normal, surface_vel, restitution, friction, r, grip=grip,
                        offset_m=offset)
    kick = table_spin_kick(params, flown)       # None, or a bounce's own spin change (a sysid latent, the envs' scatter)
    if kick is not None:
        spin = jnp.where(is_table, spin + kick, spin)
    out = BallState(pos=pos, vel=jnp.where(hit, vel, flown.vel), spin=jnp.where(hit, spin, flown.spin))

    # Centre crossing y = 0 within [0, tau): over (or around) the net.
    t_cross = first_fall_time(side_y * x[1], side_y * v[1], 0.5 * side_y * a[1], tau, 0.0)
    crossed = (t_cross < tau) & ~is_net
    z_cross = _along(x, v, a, jnp.where(crossed, t_cross, 0.0))[2]

    t_abs = t0 + tau
    ev = ev.replace(
        table_bounce=ev.table_bounce | is_table,
        table_bounce_pos=jnp.where(is_table, out.pos, ev.table_bounce_pos),
        table_bounce_time_s=jnp.where(is_table, t_abs, ev.table_bounce_time_s),
        net_hit=ev.net_hit | is_net,
        net_hit_time_s=jnp.where(is_net, t_abs, ev.net_hit_time_s),
        net_cross=ev.net_cross | crossed,
        net_cross_height_m=jnp.where(crossed, z_cross - C.NET_HEIGHT_M, ev.net_cross_height_m),
        net_cross_time_s=jnp.where(crossed, t0 + t_cross, ev.net_cross_time_s),
        floor_hit=ev.floor_hit | is_floor,
        floor_hit_time_s=jnp.where(is_floor, t_abs, ev.floor_hit_time_s),
        paddle_hit=ev.paddle_hit | is_paddle,
        paddle_hit_pos=jnp.where(is_paddle, out.pos, ev.paddle_hit_pos),
        paddle_hit_time_s=jnp.where(is_paddle, t_abs, ev.paddle_hit_time_s),
    )
    return out, t_abs, ev


def step(model: BallModel, params: BallParams, state: BallState, dt_s=None,
         paddle: Paddle | None = None) -> tuple[BallState, StepEvents]:
    """Advance one ball by `dt_s` (default `model.dt_s`) with impacts at their time of
    contact. `paddle` is the blade's pose and velocity at the start of the step (or None)."""
    dt = jnp.asarray(model.dt_s if dt_s is None else dt_s, jnp.float32)
    ev = StepEvents.none()
    t = jnp.zeros((), jnp.float32)
    if model.max_impacts_per_step == 1:
        # One contact per step (the sysid fits): no loop to trace, batch and differentiate.
        state, t, ev = _segment(model, params, state, t, dt, paddle, ev)
    else:
        # A loop, not unrolled unless `model.unroll_impacts`: one compiled pass body keeps compile
        # time flat in the budget. Its clock and events start batched wherever the state is, so
        # the loop's batching fixpoint holds after one pass over the body (ttjax.batching).
        t, ev = batched_like(state.pos, (t, ev))
        state, t, ev = jax.lax.fori_loop(
            0, model.max_impacts_per_step,
            lambda _, c: _segment(model, params, c[0], c[1], dt, paddle, c[2]), (state, t, ev),
            unroll=bool(model.unroll_impacts))
    remaining = dt - t
    before = state
    state = fly(model, params, state, remaining, model.post_contact_integrator)
    # Contact budget spent (a ball resting or rattling on a surface): the rest of the step
    # was flown contact-free. Flag it only if that flight went into something, and keep
    # the ball out of the table and floor rather than let it sink through.
    r = params.radius_m
    over_table = (jnp.abs(state.pos[0]) <= C.TABLE_HALF_WIDTH_M) & (jnp.abs(state.pos[1]) <= C.TABLE_HALF_LENGTH_M)
    sunk_table = over_table & (state.pos[2] < r) & (state.pos[2] > 0)
    sunk_floor = state.pos[2] < C.FLOOR_Z_M + r
    through_net = ((before.pos[1] >= 0) != (state.pos[1] >= 0)) & (jnp.abs(state.pos[0]) <= C.NET_HALF_SPAN_M) & (
        state.pos[2] <= C.NET_HEIGHT_M) & (state.pos[2] > -r)
    into_paddle = jnp.bool_(False)
    if paddle is not None:
        pad0, pad1 = paddle_at(paddle, t), paddle_at(paddle, dt)
        d0 = jnp.dot(pad0.rot[:, 2], before.pos - pad0.pos)
        rel = state.pos - pad1.pos
        d1 = jnp.dot(pad1.rot[:, 2], rel)
        in_disc = jnp.dot(rel, rel) - d1 * d1 <= pad1.radius_m ** 2
        into_paddle = in_disc & ((jnp.abs(d1) < r + pad1.half_thickness_m) | ((d0 >= 0) != (d1 >= 0)))
    unresolved = (remaining > 0) & (sunk_table | sunk_floor | through_net | into_paddle)
    sunk_table, sunk_floor = unresolved & sunk_table, unresolved & sunk_floor
    z_out = jnp.where(sunk_table, r, jnp.where(sunk_floor, C.FLOOR_Z_M + r, state.pos[2]))
    vz_out = jnp.where(sunk_table | sunk_floor, jnp.maximum(state.vel[2], 0.0), state.vel[2])
    state = state.replace(pos=state.pos.at[2].set(z_out), vel=state.vel.at[2].set(vz_out))
    finite = jnp.all(jnp.isfinite(state.pos)) & jnp.all(jnp.isfinite(state.vel)) & jnp.all(jnp.isfinite(state.spin))
    return state, ev.replace(unresolved_contact=unresolved, nonfinite=~finite)


def rollout(model: BallModel, params: BallParams, state0: BallState, n_steps: int, dt_s=None,
            paddle: Paddle | None = None) -> tuple[BallState, StepEvents]:
    """`n_steps` steps by `lax.scan`. Returns states with a leading axis n_steps + 1 (state0
    first) and events with a leading axis n_steps. `paddle`: None, one Paddle held for every
    step, or a Paddle whose leaves have a leading n_steps axis (its pose at each step)."""
    scanned = paddle is not None and paddle.pos.ndim == 2

    def body(s, pad):
        s2, ev = step(model, params, s, dt_s, pad if scanned else paddle)
        return s2, (s2, ev)

    _, (states, events) = jax.lax.scan(body, state0, paddle if scanned else None, length=n_steps)
    states = jax.tree.map(lambda a0, a: jnp.concatenate([a0[None], a]), state0, states)
    return states, events
