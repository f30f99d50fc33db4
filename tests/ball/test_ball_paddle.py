"""Randomized fast hits on a moving, rotating paddle: the hit fires at the time of contact,
restitution holds in the paddle frame, and the ball never ends up inside or behind the blade."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from ttjax import ball

N_BALLS = 192
N_STEPS = 4


def _cases(seed, dt_s, params):
    """Ball and paddle set up (independently of ttjax.ball's kinematics) so that, in vacuum,
    the ball centre touches a face of the rotating blade at a known time t_c inside step 0."""
    rng = np.random.default_rng(seed)
    r_ball = float(params.radius_m)
    radius_p, half_p = ball.paddle_dimensions()
    rot0 = Rotation.random(N_BALLS, random_state=rng)
    normal0 = rot0.as_matrix()[:, :, 2]
    side = rng.choice([-1.0, 1.0], N_BALLS)
    pad_pos0 = np.column_stack([rng.uniform(-0.5, 0.5, N_BALLS), rng.uniform(-1.8, -1.2, N_BALLS),
                                rng.uniform(1.0, 1.5, N_BALLS)])
    pad_vel = rng.normal(size=(N_BALLS, 3))
    pad_vel *= (rng.uniform(0, 15, N_BALLS) / np.linalg.norm(pad_vel, axis=1))[:, None]
    pad_w = rng.normal(size=(N_BALLS, 3))
    pad_w *= (rng.uniform(0, 10, N_BALLS) / np.linalg.norm(pad_w, axis=1))[:, None]
    t_c = rng.uniform(0.05, 0.95, N_BALLS) * dt_s

    # Relative approach: 5-30 m/s, up to 45 degrees off the face normal.
    speed = rng.uniform(5, 30, N_BALLS)
    tilt = np.radians(rng.uniform(0, 45, N_BALLS))
    tangent = np.cross(normal0, rng.normal(size=(N_BALLS, 3)))
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    v_rel = speed[:, None] * (-side[:, None] * normal0 * np.cos(tilt)[:, None] + tangent * np.sin(tilt)[:, None])
    v_ball = pad_vel + v_rel

    # Touch point at t_c: on the rotated face, within 0.3 of the blade radius of its centre.
    rot_c = Rotation.from_rotvec(pad_w * t_c[:, None]) * rot0
    local = np.column_stack([rng.uniform(-0.2, 0.2, (N_BALLS, 2)) * radius_p,
                             side * (r_ball + half_p)])
    centre_c = pad_pos0 + pad_vel * t_c[:, None] + rot_c.apply(local)
    g = np.array([0, 0, -float(params.gravity_mps2)])
    b0 = centre_c - v_ball * t_c[:, None] - 0.5 * g * t_c[:, None] ** 2
    v_contact = v_ball + g * t_c[:, None]
    surface_vel = pad_vel + np.cross(pad_w, (centre_c - side[:, None] * rot_c.as_matrix()[:, :, 2] * r_ball) - (pad_pos0 + pad_vel * t_c[:, None]))
    vn_before = np.sum((v_contact - surface_vel) * rot_c.as_matrix()[:, :, 2], 1) * side

    # Paddle pose at the start of every step (scanned by rollout).
    ts = dt_s * np.arange(N_STEPS)
    rots = np.stack([(Rotation.from_rotvec(pad_w * t) * rot0).as_matrix() for t in ts], axis=1)
    poss = pad_pos0[:, None] + pad_vel[:, None] * ts[None, :, None]
    f = lambda a: jnp.asarray(a, jnp.float32)
    paddles = ball.Paddle(pos=f(poss), rot=f(rots), vel=f(np.repeat(pad_vel[:, None], N_STEPS, 1)),
                          ang_vel=f(np.repeat(pad_w[:, None], N_STEPS, 1)),
                          radius_m=f(np.full((N_BALLS, N_STEPS), radius_p)),
                          half_thickness_m=f(np.full((N_BALLS, N_STEPS), half_p)))
    state0 = ball.BallState.make(f(b0), f(v_ball), f(rng.normal(0, 50, (N_BALLS, 3))))
    end_rot = (Rotation.from_rotvec(pad_w * dt_s * N_STEPS) * rot0).as_matrix()
    return dict(state0=state0, paddles=paddles, t_c=t_c, side=side, vn_before=vn_before,
                pad_pos0=pad_pos0, pad_vel=pad_vel, pad_w=pad_w, rot0=rot0, reach=r_ball + half_p,
                radius_p=radius_p)


@pytest.fixture(scope="module")
def hit_fn():
    _, params = ball.isr_model()
    model = ball.BallModel(flight_terms=("gravity",), integrator="isr")
    fn = jax.jit(jax.vmap(lambda s, pad, dt: ball.rollout(model, params, s, N_STEPS, dt, pad),
                          in_axes=(0, 0, None)))
    return params, fn


@pytest.mark.parametrize("dt_s,seed", [(1 / 75, 0), (0.004, 1)])
def test_fast_paddle_hits_never_tunnel(hit_fn, dt_s, seed):
    params, fn = hit_fn
    c = _cases(seed, dt_s, params)
    states, events = fn(c["state0"], c["paddles"], jnp.float32(dt_s))
    hit0 = np.asarray(events.paddle_hit[:, 0])
    assert hit0.all(), f"{(~hit0).sum()} of {N_BALLS} hits missed"
    # Contact time: at t_c, or earlier only if the rotating blade swept into the ball first.
    t_hit = np.asarray(events.paddle_hit_time_s[:, 0])
    assert np.all(t_hit <= c["t_c"] + 2e-6)
    assert np.median(np.abs(t_hit - c["t_c"])) < 1e-6

    # Every later state: in front of the face it was hit on, or clear of the disc.
    for k in range(1, N_STEPS + 1):
        t = dt_s * k
        rot = (Rotation.from_rotvec(c["pad_w"] * t) * c["rot0"]).as_matrix()
        rel = np.asarray(states.pos[:, k], np.float64) - (c["pad_pos0"] + c["pad_vel"] * t)
        d = np.sum(rel * rot[:, :, 2], 1) * c["side"]
        radial = np.sqrt(np.maximum(np.sum(rel ** 2, 1) - d ** 2, 0))
        ok = (d >= c["reach"] - 1e-4) | (radial > c["radius_p"])
        assert ok.all(), f"step {k}: {(~ok).sum()} balls inside or behind the blade"


def test_paddle_restitution_in_the_paddle_frame(hit_fn):
    params, _ = hit_fn
    c = _cases(2, 1 / 75, params)
    # At the contact configuration: normal relative velocity reverses with exactly e.
    i = 0
    t = c["t_c"][i]
    rot = (Rotation.from_rotvec(c["pad_w"][i] * t) * c["rot0"][i]).as_matrix()
    centre = c["pad_pos0"][i] + c["pad_vel"][i] * t
    n = rot[:, 2] * c["side"][i]
    pos = centre + n * c["reach"]
    v = np.asarray(c["state0"].vel[i]) + np.array([0, 0, -float(params.gravity_mps2)]) * t
    pad = ball.Paddle.make(centre, rot, c["pad_vel"][i], c["pad_w"][i])
    out = ball.paddle_impact(params, ball.BallState.make(pos, v, c["state0"].spin[i]), pad)
    contact = pos - float(params.radius_m) * n
    surf = c["pad_vel"][i] + np.cross(c["pad_w"][i], contact - centre)
    vn0, vn1 = np.dot(v - surf, n), np.dot(np.asarray(out.vel) - surf, n)
    assert vn0 < 0
    assert vn1 == pytest.approx(-float(params.paddle_restitution) * vn0, rel=1e-5)


def test_grad_through_a_paddle_hit_matches_closed_form():
    """Head-on hit on a blade approaching at u: contact time t_c = (y0 - p0 - reach)/(v + u),
    outgoing v' = u + e (v + u). jax.grad through `step` (bracket + Newton contact search)
    must give the derivatives of the closed form with respect to u."""
    _, params = ball.isr_model()
    model = ball.BallModel(flight_terms=("gravity",), integrator="isr")
    e = float(params.paddle_restitution)
    radius_p, half_p = ball.paddle_dimensions()
    reach = float(params.radius_m) + half_p
    y0, v, p0, dt = -1.1, 8.0, -1.2, 1 / 75  # contact at ~7 ms, inside the step
    rot = jnp.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])  # face normal +y

    def end_y_vy_hit(u):
        pad = ball.Paddle.make((0.0, p0, 0.5), rot, jnp.stack([0.0, u, 0.0]))
        s, ev = ball.step(model, params, ball.BallState.make((0.0, y0, 0.5), (0.0, -v, 0.0)), dt, pad)
        return jnp.stack([s.pos[1], s.vel[1], ev.paddle_hit.astype(jnp.float32)])

    def closed_form(u):
        t_c = (y0 - p0 - reach) / (v + u)
        v_out = u + e * (v + u)
        return np.array([p0 + u * t_c + reach + v_out * (dt - t_c), v_out])

    u = 3.0
    # Forward mode: value and derivative from one compile.
    value, deriv = jax.jit(lambda u: jax.jvp(end_y_vy_hit, (u,), (jnp.ones_like(u),)))(jnp.float32(u))
    assert float(value[2]) == 1.0  # the hit happened inside the step
    h = 1e-4
    expected = (closed_form(u + h) - closed_form(u - h)) / (2 * h)
    np.testing.assert_allclose(deriv[:2], expected, rtol=1e-3)
    np.testing.assert_allclose(value[:2], closed_form(u), rtol=1e-5)
