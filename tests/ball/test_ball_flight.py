"""Flight accuracy: vacuum parabola, drag flight against a tight solve_ivp, terminal speed."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ttjax import ball

F32_EPS = float(np.finfo(np.float32).eps)


@functools.lru_cache(maxsize=None)
def _rollout(model, n_steps):
    """One compiled batch rollout per (model, n_steps); params and dt are traced, so tests
    that differ only in those share it (vacuum = the drag model with Kd = 0)."""
    return jax.jit(jax.vmap(lambda p, s, dt: ball.rollout(model, p, s, n_steps, dt)[0],
                            in_axes=(None, 0, None)))


def _batch(p0s, v0s):
    return ball.BallState.make(np.asarray(p0s, np.float32), np.asarray(v0s, np.float32),
                               np.zeros((len(p0s), 3), np.float32))


# Lobs that stay 1.5-4.3 m above the floor for 1.5 s (no contact), at several headings.
P0 = [[0.0, 1.2, 1.5], [0.3, -0.5, 1.6], [-0.4, 0.1, 1.7]]
V0 = [[1.0, -8.0, 7.4], [-2.0, 6.0, 7.5], [0.5, -15.0, 7.6]]
RK4_DT_S, RK4_STEPS = 0.002, 750
ALL_TERMS = ("gravity", "drag", "magnus", "spin_decay")  # zeroed coefficients switch terms off


@pytest.mark.parametrize("integrator", ["isr", "rk4"])
def test_vacuum_flight_is_the_parabola(integrator):
    model, params = ball.isr_model()
    model = model.replace(integrator=integrator, dt_s=RK4_DT_S)
    if integrator == "rk4":
        model = model.replace(flight_terms=ALL_TERMS)
    dt_s, n = RK4_DT_S, RK4_STEPS
    vacuum = params.replace(drag_kd_per_m=jnp.float32(0.0))
    pos = np.asarray(_rollout(model, n)(vacuum, _batch(P0, V0), dt_s).pos, np.float64)
    t = dt_s * np.arange(n + 1)[None, :, None]
    g = np.array([0, 0, -float(params.gravity_mps2)])
    exact = np.asarray(P0)[:, None] + np.asarray(V0)[:, None] * t + 0.5 * g * t ** 2
    # Both updates are exact for constant acceleration, so only float32 rounding is left:
    # at most about one ulp of the largest coordinate per step, accumulated over n steps.
    bound = n * F32_EPS * np.abs(exact).max()
    assert np.abs(pos - exact).max() < bound


def _reference(params, p0, v0, t_eval):
    g = float(params.gravity_mps2)
    kd = float(params.drag_kd_per_m)

    def f(_, y):
        v = y[3:]
        return np.concatenate([v, [0, 0, -g] - kd * np.linalg.norm(v) * v])

    sol = solve_ivp(f, (0, t_eval[-1]), np.concatenate([p0, v0]), t_eval=t_eval, method="DOP853",
                    rtol=1e-10, atol=1e-12)
    return sol.y[:3].T


@pytest.mark.parametrize("integrator", ["isr", "rk4"])
def test_drag_flight_matches_solve_ivp_to_1mm(integrator):
    """i-S2R update at the preset's step (the CLI default), RK4 at 2 ms."""
    model, params = ball.isr_model()
    if integrator == "rk4":
        model = model.replace(integrator=integrator, dt_s=RK4_DT_S, flight_terms=ALL_TERMS)
    dt_s = model.dt_s
    n = round(1.5 / dt_s)
    pos = np.asarray(_rollout(model, n)(params, _batch(P0, V0), dt_s).pos, np.float64)
    t = dt_s * np.arange(n + 1)
    for i in range(len(P0)):
        err = np.abs(pos[i] - _reference(params, np.array(P0[i]), np.array(V0[i]), t)).max()
        assert err < 1e-3, (integrator, i, err)


def test_terminal_speed_is_sqrt_g_over_kd():
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=RK4_DT_S, flight_terms=ALL_TERMS)
    v_terminal = float(np.sqrt(params.gravity_mps2 / params.drag_kd_per_m))
    # From rest and from twice the terminal speed downward: both converge to v_t with time
    # constant v_t / g ~ 0.85 s; after 750 x 10 ms = 7.5 s the residual is ~1e-7 relative.
    states = _rollout(model, RK4_STEPS)(params, _batch([[0, 0, 500.0], [0, 0, 500.0]],
                                                       [[0, 0, 0.0], [0, 0, -2 * v_terminal]]), 0.01)
    vz = np.asarray(states.vel[:, -1, 2])
    np.testing.assert_allclose(-vz, v_terminal, rtol=1e-5)
    assert float(params.drag_kd_per_m) == pytest.approx(0.141, abs=5e-4)  # seed 000 C.4


def test_magnus_and_spin_decay_flight_matches_solve_ivp():
    """Gao's Magnus (seed 001 Eq. 3) with spin decay, RK4 at 2 ms, against solve_ivp."""
    model, _ = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=RK4_DT_S, flight_terms=ALL_TERMS)
    _, params = ball.gao_model()
    params = params.replace(spin_decay_per_s=jnp.float32(0.3))
    kd, km, c = (float(params.drag_kd_per_m), float(params.magnus_km), float(params.spin_decay_per_s))
    g = float(params.gravity_mps2)
    spins = np.array([[0, 150.0, 0], [-200.0, 0, 50.0], [80.0, -120.0, 30.0]], np.float32)
    p0 = np.asarray(P0) + [0, 0, 2.0]  # Magnus pulls some of these down: keep them off the floor
    states = _rollout(model, RK4_STEPS)(params, ball.BallState.make(np.asarray(p0, np.float32),
                                                                     np.asarray(V0, np.float32), spins), RK4_DT_S)

    def f(_, y):
        v, w = y[3:6], y[6:]
        return np.concatenate([v, [0, 0, -g] - kd * np.linalg.norm(v) * v + km * np.cross(w, v), -c * w])

    t = RK4_DT_S * np.arange(RK4_STEPS + 1)
    for i in range(len(P0)):
        sol = solve_ivp(f, (0, t[-1]), np.concatenate([p0[i], V0[i], spins[i]]), t_eval=t, method="DOP853",
                        rtol=1e-10, atol=1e-12)
        assert np.abs(np.asarray(states.pos[i], np.float64) - sol.y[:3].T).max() < 1e-3
        np.testing.assert_allclose(states.spin[i], sol.y[6:].T, rtol=1e-5, atol=1e-3)
    # and the Magnus term did bend the flight (it is not switched off)
    no_spin = _rollout(model, RK4_STEPS)(params, _batch(p0, V0), RK4_DT_S)
    assert np.abs(np.asarray(no_spin.pos[:, -1] - states.pos[:, -1])).max() > 0.05


def test_magnus_saturation_scales_the_lift_by_one_over_one_plus_c_s():
    """ball.MAGNUS_SATURATION c: the lift is k_M (w x v_rel) / (1 + c S), S = r |w| / |v_rel|;
    c = 0 is the linear lift to the last bit, and only the Magnus term changes."""
    _, params = ball.gao_model()
    state = ball.BallState.make((0.0, 0.0, 1.0), (1.0, -4.0, 0.5), (120.0, -30.0, 10.0))
    lin, _ = ball.FLIGHT_TERMS["magnus"](params, state)
    zero, _ = ball.FLIGHT_TERMS["magnus"](params.replace(extra={ball.MAGNUS_SATURATION: jnp.float32(0.0)}), state)
    np.testing.assert_array_equal(zero, lin)
    sat, _ = ball.FLIGHT_TERMS["magnus"](params.replace(extra={ball.MAGNUS_SATURATION: jnp.float32(1.5)}), state)
    s_ratio = float(params.radius_m) * np.linalg.norm(state.spin) / np.linalg.norm(state.vel - params.wind_mps)
    np.testing.assert_allclose(sat, np.asarray(lin) / (1 + 1.5 * s_ratio), rtol=1e-5)
    assert np.linalg.norm(lin) > 0.5


def test_a_flight_s_own_drag_offset_adds_to_the_law_s_kd():
    """ball.DRAG_KD_OFFSET (sysid's drag_scatter latent, the envs' per-episode draw): the drag is that of
    Kd + offset, 0 is the law's drag to the last bit, and only the drag term changes."""
    _, params = ball.gao_model()
    state = ball.BallState.make((0.0, 0.0, 1.0), (1.0, -4.0, 0.5), (120.0, -30.0, 10.0))
    law, _ = ball.FLIGHT_TERMS["drag"](params, state)
    zero, _ = ball.FLIGHT_TERMS["drag"](params.replace(extra={ball.DRAG_KD_OFFSET: jnp.float32(0.0)}), state)
    np.testing.assert_array_equal(zero, law)
    more, _ = ball.FLIGHT_TERMS["drag"](params.replace(extra={ball.DRAG_KD_OFFSET: jnp.float32(0.02)}), state)
    kd = float(params.drag_kd_per_m)
    np.testing.assert_allclose(more, np.asarray(law) * (kd + 0.02) / kd, rtol=1e-5)
    lift, _ = ball.FLIGHT_TERMS["magnus"](params.replace(extra={ball.DRAG_KD_OFFSET: jnp.float32(0.02)}), state)
    np.testing.assert_array_equal(lift, ball.FLIGHT_TERMS["magnus"](params, state)[0])


def test_a_wind_field_is_the_local_wind_to_every_air_term_and_uniform_at_zero_gradient():
    """ball.WIND_GRADIENT G: the air at p moves at wind + G p, and drag, Magnus, linear drag and
    spin drag all act on the velocity relative to it; G = 0 is the uniform wind to the last bit.
    Flown from a lob, the field's drift matches solve_ivp's to 1 mm."""
    model, params = ball.gao_model()
    model = model.replace(flight_terms=model.flight_terms + ("linear_drag", "spin_drag"))
    extra = {"linear_drag_per_s": jnp.float32(0.05), "drag_spin_kd_per_m": jnp.float32(0.1)}
    params = params.replace(wind_mps=jnp.asarray([0.2, -0.3, 0.0], jnp.float32), extra=extra)
    state = ball.BallState.make((0.4, 1.1, 0.5), (0.5, -4.5, 1.0), (80.0, -30.0, 10.0))
    gradient = np.array([[0.0, 1.0, 0.0], [0.0, -0.5, 0.2], [0.1, 0.0, 0.0]], np.float32)
    local = params.replace(wind_mps=params.wind_mps + jnp.asarray(gradient @ np.asarray(state.pos), jnp.float32))
    field = params.replace(extra={**extra, ball.WIND_GRADIENT: jnp.asarray(gradient.reshape(-1))})
    zero = params.replace(extra={**extra, ball.WIND_GRADIENT: jnp.zeros(9, jnp.float32)})
    for name in model.flight_terms:
        np.testing.assert_allclose(ball.FLIGHT_TERMS[name](field, state)[0],
                                   ball.FLIGHT_TERMS[name](local, state)[0], rtol=1e-5, atol=1e-6, err_msg=name)
        np.testing.assert_array_equal(ball.FLIGHT_TERMS[name](zero, state)[0], ball.FLIGHT_TERMS[name](params, state)[0])
    assert np.linalg.norm(ball.derivatives(model, field, state)[0] - ball.derivatives(model, params, state)[0]) > 0.3

    isr, p0 = ball.isr_model()
    rk4 = isr.replace(integrator="rk4", dt_s=RK4_DT_S, flight_terms=ALL_TERMS)    # spinless: drag acts
    g2 = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]])    # a cross wind turning over along y
    pf = p0.replace(extra={ball.WIND_GRADIENT: jnp.asarray(g2.reshape(-1), jnp.float32)})
    n = round(1.5 / RK4_DT_S)
    pos = np.asarray(_rollout(rk4, n)(pf, _batch(P0, V0), RK4_DT_S).pos, np.float64)
    g, kd = float(p0.gravity_mps2), float(p0.drag_kd_per_m)

    def f(_, y):
        v_rel = y[3:] - g2 @ y[:3]
        return np.concatenate([y[3:], [0, 0, -g] - kd * np.linalg.norm(v_rel) * v_rel])

    t = RK4_DT_S * np.arange(n + 1)
    for i in range(len(P0)):
        ref = solve_ivp(f, (0, t[-1]), np.concatenate([P0[i], V0[i]]), t_eval=t, method="DOP853",
                        rtol=1e-10, atol=1e-12).y[:3].T
        assert np.abs(pos[i] - ref).max() < 1e-3, i
        assert np.abs(pos[i] - _reference(p0, np.array(P0[i]), np.array(V0[i]), t)).max() > 0.02, i
