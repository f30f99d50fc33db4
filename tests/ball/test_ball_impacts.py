"""Impacts: exact restitution, Nakashima sliding/rolling closed forms, energy, net, floor, table edge."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import ball
from ttjax import constants as C

R = 0.02


def _nakashima(v, w, e, mu, r):
    """REFERENCE.md 'Bounce' (Nakashima et al. 2010), written out component by component."""
    vx, vy, vz = v
    wx, wy, wz = w
    u = np.array([vx - r * wy, vy + r * wx])
    alpha = mu * (1 + e) * abs(vz) / np.linalg.norm(u)
    alpha = min(alpha, 0.4)  # rolling
    return (np.array([(1 - alpha) * vx + alpha * r * wy, (1 - alpha) * vy - alpha * r * wx, -e * vz]),
            np.array([-(3 * alpha / (2 * r)) * vy + (1 - 3 * alpha / 2) * wx,
                      (3 * alpha / (2 * r)) * vx + (1 - 3 * alpha / 2) * wy, wz]), alpha)


@pytest.mark.parametrize("v,w,mu,regime", [
    ((3.0, 0.0, -4.0), (0.0, 0.0, 0.0), 0.1, "sliding"),
    ((2.0, -1.5, -3.0), (40.0, -60.0, 10.0), 0.05, "sliding"),
    ((3.0, 0.0, -4.0), (0.0, 0.0, 0.0), 0.5, "rolling"),
    ((-1.0, 2.5, -5.0), (-80.0, 120.0, 0.0), 0.3, "rolling"),
])
def test_coulomb_table_matches_nakashima(v, w, mu, regime):
    model = ball.BallModel(table_impact="coulomb")
    _, params = ball.isr_model()
    params = params.replace(table_restitution=jnp.float32(0.9), table_friction=jnp.float32(mu))
    out = ball.table_impact(model, params, ball.BallState.make((0, 0, R), v, w))
    v_ref, w_ref, alpha = _nakashima(np.array(v), np.array(w), 0.9, mu, R)
    assert (alpha < 0.4) == (regime == "sliding")
    np.testing.assert_allclose(out.vel, v_ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(out.spin, w_ref, rtol=1e-5, atol=1e-3)
    if regime == "rolling":  # contact point leaves without slip
        slip = np.asarray(out.vel[:2]) + R * np.array([-out.spin[1], out.spin[0]])
        np.testing.assert_allclose(slip, 0.0, atol=1e-5)


@pytest.mark.parametrize("grip", [0.0, 0.2, 0.5])
def test_table_grip_overshoots_rolling_by_e_t_and_keeps_angular_momentum(grip):
    """Tangential restitution e_t (ball.TABLE_GRIP): a bounce that reaches rolling leaves with the
    contact-point slip reversed to -e_t u; the angular momentum about the contact point is that of
    a rigid shell (I = 2/3 m r^2) whatever e_t; a sliding bounce is not touched."""
    model = ball.BallModel(table_impact="coulomb")
    _, params = ball.isr_model()
    params = params.replace(table_restitution=jnp.float32(0.9), table_friction=jnp.float32(2.0),
                            extra={ball.TABLE_GRIP: jnp.float32(grip)})
    v, w = np.array([0.5, -3.4, -3.1]), np.array([-8.0, 20.0, 5.0])
    out = ball.table_impact(model, params, ball.BallState.make((0, 0, R), v, w))
    slip = lambda vel, spin: np.asarray(vel[:2]) + R * np.array([-spin[1], spin[0]])
    np.testing.assert_allclose(slip(out.vel, out.spin), -grip * slip(v, w), atol=1e-4)
    # L about the contact point per unit mass: (centre - contact) x v + k r^2 w, tangential part kept
    k = ball.shell_inertia_factor()
    lc = lambda vel, spin: np.cross([0, 0, R], vel)[:2] + k * R * R * np.asarray(spin[:2])
    np.testing.assert_allclose(lc(out.vel, out.spin), lc(v, w), atol=1e-6)
    assert float(out.spin[2]) == pytest.approx(5.0)
    sliding = params.replace(table_friction=jnp.float32(0.05))
    base = ball.table_impact(model, sliding.replace(extra={}), ball.BallState.make((0, 0, R), v, w))
    with_grip = ball.table_impact(model, sliding, ball.BallState.make((0, 0, R), v, w))
    np.testing.assert_allclose(with_grip.vel, base.vel, atol=1e-6)
    np.testing.assert_allclose(with_grip.spin, base.spin, atol=1e-4)
    # the simulator's step (its own single collide) bounces with the same grip
    fall = model.replace(flight_terms=("gravity",))
    stepped, ev = _grip_step(fall)(params, ball.BallState.make((0.3, 0.5, R + 0.01), v, w), 0.01)
    assert bool(ev.table_bounce)
    np.testing.assert_allclose(slip(stepped.vel, stepped.spin), -grip * slip(v, w), atol=1e-4)


@pytest.mark.parametrize("mu", [0.05, 2.0])
def test_table_normal_offset_turns_the_ball_by_its_torque(mu):
    """The normal force D ahead of the centre (ball.TABLE_NORMAL_OFFSET): the angular momentum about
    the contact point changes by exactly that force's angular impulse D J_n (t x n) (t along the
    centre's tangential motion); a sliding bounce takes the rigid shell's friction impulse; a rolling
    one still ends without slip, with more speed lost than the rigid cap 0.4 |u|."""
    model = ball.BallModel(table_impact="coulomb")
    _, params = ball.isr_model()
    offset = 0.003
    params = params.replace(table_restitution=jnp.float32(0.9), table_friction=jnp.float32(mu))
    with_offset = params.replace(extra={ball.TABLE_NORMAL_OFFSET: jnp.float32(offset)})
    v, w = np.array([0.5, -3.4, -3.1]), np.array([-8.0, 20.0, 5.0])
    rigid = ball.table_impact(model, params, ball.BallState.make((0, 0, R), v, w))
    out = ball.table_impact(model, with_offset, ball.BallState.make((0, 0, R), v, w))
    k = ball.shell_inertia_factor()
    lc = lambda vel, spin: np.cross([0, 0, R], vel)[:2] + k * R * R * np.asarray(spin[:2])
    t = v[:2] / np.linalg.norm(v[:2])
    j_n = 1.9 * 3.1
    np.testing.assert_allclose(lc(out.vel, out.spin) - lc(v, w), offset * j_n * np.array([t[1], -t[0]]), atol=1e-5)
    assert float(out.spin[2]) == pytest.approx(5.0)
    np.testing.assert_allclose(out.vel[2], rigid.vel[2], rtol=1e-6)
    slip = lambda vel, spin: np.asarray(vel[:2]) + R * np.array([-spin[1], spin[0]])
    u = np.linalg.norm(slip(v, w))
    if mu < 0.4:  # sliding: the friction impulse of the rigid shell, mu (1 + e) |v_n|
        np.testing.assert_allclose(np.linalg.norm(out.vel[:2] - v[:2]), np.linalg.norm(rigid.vel[:2] - v[:2]),
                                   rtol=1e-5)
        np.testing.assert_allclose(np.linalg.norm(out.vel[:2] - v[:2]), mu * j_n, rtol=1e-5)
    else:         # rolling: no slip at the end, more speed along the table lost than 0.4 |u|
        np.testing.assert_allclose(slip(out.vel, out.spin), 0.0, atol=1e-4)
        assert np.linalg.norm(out.vel[:2] - v[:2]) > 0.4 * u + 0.05
    # the simulator's step (its own single collide) bounces with the same offset
    fall = model.replace(flight_terms=("gravity",))
    start = ball.BallState.make((0.3, 0.5, R + 0.01), v, w)
    stepped, ev = _grip_step(fall)(with_offset, start, 0.01)
    stepped_rigid, _ = _grip_step(fall)(params, start, 0.01)
    assert bool(ev.table_bounce)
    j_n = 1.9 * (3.1 + float(params.gravity_mps2) * float(ev.table_bounce_time_s))   # (1 + e) |v_n| at the bounce
    np.testing.assert_allclose(lc(stepped.vel, stepped.spin) - lc(stepped_rigid.vel, stepped_rigid.spin),
                               offset * j_n * np.array([t[1], -t[0]]), atol=2e-5)


@functools.lru_cache(maxsize=None)
def _grip_step(model):
    return jax.jit(functools.partial(ball.step, model))


def test_restitution_only_table_keeps_tangential_and_spin():
    model, params = ball.isr_model()
    s = ball.BallState.make((0.1, -0.3, R), (1.5, -4.0, -3.0), (10.0, 20.0, 30.0))
    out = ball.table_impact(model, params, s)
    np.testing.assert_allclose(out.vel, [1.5, -4.0, 3.0 * float(params.table_restitution)], rtol=1e-6)
    np.testing.assert_allclose(out.spin, s.spin)


def test_a_tilted_contact_normal_reflects_the_bounce_about_its_own_plane():
    """ball.TABLE_NORMAL_TILT turns the table's normal (the sysid bounce_scatter latent, the envs'
    per-episode scatter): a frictionless elastic bounce reflects the velocity about the tilted plane
    (speed kept, the normal component reversed), in `table_impact` and in a rollout step alike."""
    model, params = ball.isr_model()
    params = params.replace(table_restitution=jnp.float32(1.0), drag_kd_per_m=jnp.float32(0.0))
    tilt = np.array([0.02, -0.01])
    n = np.array([tilt[1], -tilt[0], 1.0]) / np.linalg.norm([tilt[1], -tilt[0], 1.0])
    v = np.array([0.5, -4.0, -3.0])
    tilted = params.replace(extra={**params.extra, ball.TABLE_NORMAL_TILT: jnp.asarray(tilt, jnp.float32)})
    out = ball.table_impact(model, tilted, ball.BallState.make((0.1, -0.3, R), v, (0, 0, 0)))
    np.testing.assert_allclose(out.vel, v - 2 * np.dot(v, n) * n, atol=1e-5)
    assert np.linalg.norm(out.vel) == pytest.approx(np.linalg.norm(v), rel=1e-6)
    # a rollout: the step's own impact takes the same normal; with no tilt in the params, +z exactly
    s0 = ball.BallState.make((0.1, -0.3, 0.3), (0.5, -4.0, 0.0))
    roll = jax.jit(lambda p: ball.rollout(model, p, s0, 200, 0.002))
    (st_t, ev_t), (st_0, ev_0) = roll(tilted), roll(params)
    k = int(np.flatnonzero(np.asarray(ev_t.table_bounce))[0])
    assert k == int(np.flatnonzero(np.asarray(ev_0.table_bounce))[0])
    v_in = np.asarray(st_0.vel[k + 1]) * np.array([1, 1, -1])      # the untilted step reflects v_z alone
    # (both flew the rest of the step after the bounce under gravity: a few mm/s apart in v_z)
    np.testing.assert_allclose(st_t.vel[k + 1], v_in - 2 * np.dot(v_in, n) * n, atol=5e-3)
    assert np.abs(np.asarray(st_t.vel[k + 1]) - np.asarray(st_0.vel[k + 1])).max() > 0.05


def test_a_bounce_s_own_restitution_and_spin_change_add_to_the_law_s():
    """ball.TABLE_RESTITUTION_KICK and ball.TABLE_SPIN_KICK (the sysid bounce_scatter and
    bounce_spin_scatter latents, the envs' per-episode scatter): a bounce's normal speed is kept to
    e + kick and its spin leaves with the law's plus the kick, in `table_impact` and in a rollout step
    alike; a ball that is not approaching the table keeps its state."""
    model, params = ball.isr_model()
    model = model.replace(table_impact="coulomb")
    kick_e, kick_w = np.float32(-0.05), np.array([10.0, -20.0, 5.0], np.float32)
    own = params.replace(extra={**params.extra, ball.TABLE_RESTITUTION_KICK: jnp.asarray(kick_e),
                                ball.TABLE_SPIN_KICK: jnp.asarray(kick_w)})
    s = ball.BallState.make((0.1, -0.3, R), (0.5, -4.0, -3.0), (30.0, 0.0, 0.0))
    law, out = ball.table_impact(model, params, s), ball.table_impact(model, own, s)
    e = float(params.table_restitution)
    assert float(law.vel[2]) == pytest.approx(3.0 * e, rel=1e-6)
    assert float(out.vel[2]) == pytest.approx(3.0 * (e + kick_e), rel=1e-6)
    only_e = params.replace(extra={**params.extra, ball.TABLE_RESTITUTION_KICK: jnp.asarray(kick_e)})
    # (the restitution change moves the friction impulse of a sliding bounce too: the spin kick is on top)
    np.testing.assert_allclose(out.spin, np.asarray(ball.table_impact(model, only_e, s).spin) + kick_w, rtol=1e-5)
    up = s.replace(vel=jnp.asarray([0.5, -4.0, 3.0], jnp.float32))
    np.testing.assert_allclose(ball.table_impact(model, own, up).spin, up.spin)
    # a rollout: the step's own bounce takes the same changes
    s0 = ball.BallState.make((0.1, -0.3, 0.3), (0.5, -4.0, 0.0), (30.0, 0.0, 0.0))
    roll = jax.jit(lambda p: ball.rollout(model, p, s0, 200, 0.002))
    (st_k, ev_k), (st_e, _), (st_0, ev_0) = roll(own), roll(only_e), roll(params)
    k = int(np.flatnonzero(np.asarray(ev_k.table_bounce))[0])
    assert k == int(np.flatnonzero(np.asarray(ev_0.table_bounce))[0])
    np.testing.assert_allclose(np.asarray(st_k.spin[k + 1]) - np.asarray(st_e.spin[k + 1]), kick_w, atol=0.5)
    v_in = float(st_0.vel[k + 1][2]) / e          # the law's rebound, back to the approach speed
    assert float(st_e.vel[k + 1][2]) == pytest.approx(v_in * (e + kick_e), abs=0.02)


@pytest.fixture(scope="module")
def run():
    """i-S2R model at 0.5 ms, 0.6 s, a batch of balls; params traced (vacuum = Kd 0)."""
    model, params = ball.isr_model()
    model = model.replace(dt_s=0.0005)
    fn = jax.jit(jax.vmap(lambda p, s: ball.rollout(model, p, s, 1200), in_axes=(None, 0)))
    return model, params, fn


def _one(fn, params, pos, vel):
    states, events = fn(params, ball.BallState.make(np.asarray([pos], np.float32), np.asarray([vel], np.float32)))
    return jax.tree.map(lambda a: a[0], states), jax.tree.map(lambda a: a[0], events)


def test_vertical_drop_rebounds_with_exactly_e(run):
    model, params, fn = run
    params = params.replace(drag_kd_per_m=jnp.float32(0.0))
    h, g, e, dt = 0.3, float(params.gravity_mps2), float(params.table_restitution), model.dt_s
    states, events = _one(fn, params, (0.2, -0.5, h), (0, 0, 0))
    k = int(np.flatnonzero(np.asarray(events.table_bounce))[0])
    t_c = float(events.table_bounce_time_s[k])
    v_contact = np.sqrt(2 * g * (h - R))
    # Exact contact time of the vacuum drop, then the rebound undone by the rest of the step.
    assert k * dt + t_c == pytest.approx(np.sqrt(2 * (h - R) / g), abs=1e-6)
    vz_after = float(states.vel[k + 1, 2]) + g * (dt - t_c)
    assert vz_after / v_contact == pytest.approx(e, abs=1e-5)
    np.testing.assert_allclose(events.table_bounce_pos[k], [0.2, -0.5, R], atol=1e-6)
    assert np.asarray(states.pos[:, 2]).min() >= R - 1e-6


def test_speed_dependent_restitution(run):
    """e = e0 - k (v_n - 3 m/s) from params.extra, the same in table_impact and in a rollout's
    exact-time bounce; without the key the restitution is the constant e0."""
    model, params = ball.isr_model()
    k, e0 = 0.05, float(params.table_restitution)
    sloped = params.replace(drag_kd_per_m=jnp.float32(0.0),
                            extra={**params.extra, ball.TABLE_RESTITUTION_SLOPE: jnp.float32(k)})
    for vz in (-1.5, -3.0, -6.0):
        s = ball.BallState.make((0.1, -0.3, R), (1.0, -4.0, vz), (0.0, 0.0, 0.0))
        e_want = e0 - k * (-vz - ball.TABLE_RESTITUTION_REF_MPS)
        assert float(ball.table_impact(model, sloped, s).vel[2]) == pytest.approx(-vz * e_want, rel=1e-6)
        assert float(ball.table_impact(model, params, s).vel[2]) == pytest.approx(-vz * e0, rel=1e-6)
    dt, g = run[0].dt_s, float(params.gravity_mps2)
    heights = np.array([0.3, 1.2])
    states, events = run[2](sloped, ball.BallState.make(np.stack([np.full(2, 0.2), np.full(2, -0.5), heights], 1)
                                                        .astype(np.float32), np.zeros((2, 3), np.float32)))
    for i, h in enumerate(heights):
        kk = int(np.flatnonzero(np.asarray(events.table_bounce[i]))[0])
        v_contact = np.sqrt(2 * g * (h - R))
        vz_after = float(states.vel[i, kk + 1, 2]) + g * (dt - float(events.table_bounce_time_s[i, kk]))
        e_want = e0 - k * (v_contact - ball.TABLE_RESTITUTION_REF_MPS)
        assert vz_after / v_contact == pytest.approx(e_want, abs=1e-4)


def test_no_table_bounce_outside_the_table(run):
    _, params, fn = run
    states, events = _one(fn, params, (C.TABLE_HALF_WIDTH_M + 0.05, 0.0, 0.3), (0, 0, 0))
    assert not bool(events.table_bounce.any())
    assert bool(events.floor_hit.any())
    assert np.asarray(states.pos[:, 2]).min() >= C.FLOOR_Z_M + R - 1e-6


def test_no_impact_adds_energy():
    """Random table (Coulomb) and paddle-at-rest impacts: kinetic energy incl. spin
    (I = 2/3 m r^2) never grows."""
    n = 4096
    rng = np.random.default_rng(0)
    _, params = ball.isr_model()
    m, k = float(params.mass_kg), ball.shell_inertia_factor()

    def energy(s):
        return 0.5 * m * jnp.sum(s.vel ** 2, -1) + 0.5 * k * m * R ** 2 * jnp.sum(s.spin ** 2, -1)

    v = rng.normal(0, 8, (n, 3)).astype(np.float32)
    v[:, 2] = -np.abs(v[:, 2]) - 0.1
    w = rng.normal(0, 150, (n, 3)).astype(np.float32)
    e = rng.uniform(0, 1, n).astype(np.float32)
    mu = rng.uniform(0, 1.5, n).astype(np.float32)
    states = ball.BallState.make(np.tile([0, 0, R], (n, 1)).astype(np.float32), v, w)
    model = ball.BallModel(table_impact="coulomb")

    @jax.jit
    def table(states, e, mu):
        p = params.replace(table_restitution=e, table_friction=mu)
        return jax.vmap(lambda s, p: ball.table_impact(model, p, s), in_axes=(0, ball.BallParams(
            **{f: (0 if f in ("table_restitution", "table_friction") else None) for f in vars(params)})))(states, p)

    out = table(states, e, mu)
    e0, e1 = np.asarray(energy(states)), np.asarray(energy(out))
    assert np.all(e1 <= e0 * (1 + 1e-5))
    assert np.mean(e1 < e0 * 0.999) > 0.9  # and it does dissipate

    # Paddle at rest, random orientation, ball approaching its face.
    q, _ = np.linalg.qr(rng.normal(size=(n, 3, 3)))
    normals = q[:, :, 2]
    v_paddle = np.where((np.sum(v * normals, 1) < 0)[:, None], v, -v).astype(np.float32)
    paddles = ball.Paddle.make(np.zeros((n, 3)), q.astype(np.float32), np.zeros((n, 3)), np.zeros((n, 3)))
    paddles = paddles.replace(radius_m=jnp.full(n, paddles.radius_m), half_thickness_m=jnp.full(n, paddles.half_thickness_m))
    at_face = ball.BallState.make((normals * (R + 0.005)).astype(np.float32), v_paddle, w)
    out = jax.jit(jax.vmap(lambda s, pd: ball.paddle_impact(params, s, pd)))(at_face, paddles)
    e0, e1 = np.asarray(energy(at_face)), np.asarray(energy(out))
    assert np.all(e1 <= e0 * (1 + 1e-5))


def test_net_hit_and_crossing(run):
    model, params, fn = run
    # Ball 0 flies low into the net; ball 1 clears it.
    states, events = fn(params, ball.BallState.make(np.array([[0.0, 1.0, 0.05], [0.0, 1.0, 0.25]], np.float32),
                                            np.array([[0.0, -6.0, 0.5], [0.0, -6.0, 1.0]], np.float32)))
    assert bool(events.net_hit[0].any()) and not bool(events.net_cross[0].any())
    k = int(np.flatnonzero(np.asarray(events.net_hit[0]))[0])
    assert float(states.vel[0, k + 1, 1]) > 0  # reflected back toward the opponent
    assert np.all(np.asarray(states.pos[0, : k + 2, 1]) >= R - 1e-6)  # never through the net
    assert not bool(events.net_hit[1].any()) and int(events.net_cross[1].sum()) == 1
    j = int(np.flatnonzero(np.asarray(events.net_cross[1]))[0])
    # Crossing height against linear interpolation of the states around it (dt = 0.5 ms).
    y0, y1 = float(states.pos[1, j, 1]), float(states.pos[1, j + 1, 1])
    z_lin = float(states.pos[1, j, 2]) + y0 / (y0 - y1) * float(states.pos[1, j + 1, 2] - states.pos[1, j, 2])
    assert float(events.net_cross_height_m[1, j]) + C.NET_HEIGHT_M == pytest.approx(z_lin, abs=1e-5)
    summary = ball.summarize_rollout(jax.tree.map(lambda a: a[1], states), jax.tree.map(lambda a: a[1], events),
                                     model.dt_s)
    assert summary["landing_side"] == "robot" and summary["table_bounces"][0]["pos_m"][1] < 0
    assert summary["net_crossings"][0]["height_above_net_m"] > 0


@pytest.fixture(scope="module")
def one_step():
    model, params = ball.isr_model()
    return params, jax.jit(jax.vmap(lambda s, dt: ball.step(model, params, s, dt), in_axes=(0, None)))


@pytest.mark.parametrize("dt_s", [0.002, 1 / 75])
def test_fast_ball_never_tunnels_through_table(one_step, dt_s):
    """30 m/s straight down, at the env substep and at the full policy step, starting at
    every height from touching to nearly a full step's travel above the table."""
    params, fn = one_step
    z0 = np.linspace(R + 1e-4, R + 0.95 * 30 * dt_s, 16)
    n = len(z0)
    start = ball.BallState.make(np.column_stack([np.full(n, 0.1), np.full(n, -0.6), z0]).astype(np.float32),
                                np.tile([2.0, -1.0, -30.0], (n, 1)).astype(np.float32))
    out, ev = fn(start, jnp.float32(dt_s))
    assert bool(ev.table_bounce.all())
    assert np.all(np.asarray(out.pos[:, 2]) >= R - 1e-6) and np.all(np.asarray(out.vel[:, 2]) > 0)


def test_impact_in_any_frame_and_on_a_moving_surface():
    """`collide` (used for the paddle) is Nakashima's table model in the surface's frame:
    rotating the whole case rotates the answer, and a surface moving at u gives the same
    relative outcome as a resting one."""
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(3)
    collide = jax.jit(ball.collide)
    for _ in range(4):
        v = np.array([rng.normal(0, 3), rng.normal(0, 3), -abs(rng.normal(0, 4)) - 0.5])
        w = rng.normal(0, 100, 3)
        e, mu = rng.uniform(0.5, 1.0), rng.uniform(0.05, 1.0)
        v_ref, w_ref, _ = _nakashima(v, w, e, mu, R)
        rot = Rotation.random(random_state=rng).as_matrix()
        u = rng.normal(0, 5, 3)  # surface velocity
        v1, w1 = collide(jnp.asarray(rot @ v + u, jnp.float32), jnp.asarray(rot @ w, jnp.float32),
                         jnp.asarray(rot[:, 2], jnp.float32), jnp.asarray(u, jnp.float32), e, mu, R)
        np.testing.assert_allclose(np.asarray(v1) - u, rot @ v_ref, atol=2e-5 * (1 + np.abs(u).max()))
        np.testing.assert_allclose(np.asarray(w1), rot @ w_ref, atol=2e-3 * (1 + np.abs(u).max()))


@pytest.mark.parametrize("dt_s", [0.002, 1 / 75])
def test_fast_ball_never_tunnels_through_net(one_step, dt_s):
    """30 m/s at the net from every distance within one step (same compiled step as above)."""
    params, fn = one_step
    y0 = np.linspace(R + 1e-4, R + 0.95 * 30 * dt_s, 16)
    n = len(y0)
    start = ball.BallState.make(np.column_stack([np.linspace(-0.9, 0.9, n), y0, np.full(n, 0.08)]).astype(np.float32),
                                np.tile([0.0, -30.0, 0.0], (n, 1)).astype(np.float32))
    out, ev = fn(start, jnp.float32(dt_s))
    assert bool(ev.net_hit.all()) and not bool(ev.net_cross.any())
    assert np.all(np.asarray(out.pos[:, 1]) >= R - 1e-6) and np.all(np.asarray(out.vel[:, 1]) > 0)


def test_midpoint_rest_of_a_bounce_step_stays_at_the_rk4_accuracy():
    """The sysid fits fly the rest of a step after its contact by the midpoint rule
    (post_contact_integrator="rk2"): spinning throws with Coulomb bounces at the fits' 16 ms RK4
    steps stay within 20 um of a 2 ms RK4 reference (RK4 there too: ~10 um), while the explicit
    update there would be off by a tenth of a millimetre (three compiles: the test's cost)."""
    from ttjax.sysid import synth

    model, params = ball.gao_model()
    model = model.replace(integrator="rk4", table_impact="coulomb", max_impacts_per_step=1,
                          flight_terms=("gravity", "drag", "magnus"))
    params = params.replace(table_friction=jnp.float32(0.25))
    throws = synth.throws(12, 3, 150.0)

    def positions(m, dt, n):
        return np.asarray(jax.vmap(lambda s: ball.rollout(m, params, s, n, dt)[0].pos)(throws), np.float64)

    ref = positions(model.replace(max_impacts_per_step=2), 0.002, 384)[:, ::8]
    err = {name: np.linalg.norm(positions(model.replace(post_contact_integrator=name), 0.016, 48) - ref, axis=-1).max()
           for name in ("rk2", "isr")}
    assert err["rk2"] < 20e-6, err
    assert err["isr"] > 50e-6, err          # the rest of the step matters: the test can tell


def test_net_hit_then_bounce_in_one_fit_step():
    """A ball low at the net meets the table a few ms after the net: at the sysid fits' 16 ms step both
    contacts fall in one step. With two contacts per step it flies as a 1 ms reference does; with one
    the bounce after the net is lost (the ball is held on the table), which is why the fits resolve
    two wherever the data show impacts at the net (sysid.loop.contacts_per_step)."""
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", post_contact_integrator="rk2")
    start = ball.BallState.make(np.array([0.1, 0.164, 0.0777], np.float32), np.array([0.0, -4.0, -1.147], np.float32))

    def path(contacts, dt, n):
        states, events = ball.rollout(model.replace(max_impacts_per_step=contacts), params, start, n, dt)
        return np.asarray(states.pos, np.float64), jax.tree.map(np.asarray, events)

    ref, ev = path(2, 0.001, 192)
    k_net, k_table = int(np.argmax(ev.net_hit)), int(np.argmax(ev.table_bounce))
    assert ev.net_hit.any() and ev.table_bounce.any() and k_net < k_table and k_net // 16 == k_table // 16
    two, _ = path(2, 0.016, 12)
    one, _ = path(1, 0.016, 12)
    assert np.abs(two - ref[::16]).max() < 1e-3
    assert np.abs(one - ref[::16]).max() > 0.05      # the test can tell
