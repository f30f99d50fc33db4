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
    return jax.jit(jax.vmap(lambda p, s: ball.rollout(model, p, s, n_steps)[0], in_axes=(None, 0)))


def _batch(p0s, v0s):
    return ball.BallState.make(np.asarray(p0s, np.float32), np.asarray(v0s, np.float32),
                               np.zeros((len(p0s), 3), np.float32))


# High above everything (no contact in 1.5 s), at several headings.
P0 = [[0.0, 1.2, 14.0], [0.3, -0.5, 12.0], [-0.4, 0.1, 13.0]]
V0 = [[1.0, -8.0, 3.0], [-2.0, 6.0, 0.5], [0.5, -15.0, 6.0]]


@pytest.mark.parametrize("integrator,dt_s", [("isr", 0.005), ("rk4", 0.01)])
def test_vacuum_flight_is_the_parabola(integrator, dt_s):
    _, params = ball.isr_model()
    model = ball.BallModel(flight_terms=("gravity",), integrator=integrator, dt_s=dt_s)
    n = round(1.5 / dt_s)
    pos = np.asarray(_rollout(model, n)(params, _batch(P0, V0)).pos, np.float64)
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


@pytest.mark.parametrize("integrator,dt_s", [("isr", None), ("rk4", 0.002)])
def test_drag_flight_matches_solve_ivp_to_1mm(integrator, dt_s):
    model, params = ball.isr_model()
    model = model.replace(integrator=integrator, dt_s=dt_s or model.dt_s)
    n = round(1.5 / model.dt_s)
    pos = np.asarray(_rollout(model, n)(params, _batch(P0, V0)).pos, np.float64)
    t = model.dt_s * np.arange(n + 1)
    for i in range(len(P0)):
        err = np.abs(pos[i] - _reference(params, np.array(P0[i]), np.array(V0[i]), t)).max()
        assert err < 1e-3, (integrator, i, err)


def test_terminal_speed_is_sqrt_g_over_kd():
    model, params = ball.isr_model()
    model = model.replace(integrator="rk4", dt_s=0.01)
    v_terminal = float(np.sqrt(params.gravity_mps2 / params.drag_kd_per_m))
    # From rest and from twice the terminal speed downward: both converge to v_t with time
    # constant v_t / g ~ 0.85 s; after 8 s the residual is below 1e-6 relative.
    states = _rollout(model, 800)(params, _batch([[0, 0, 500.0], [0, 0, 500.0]],
                                                 [[0, 0, 0.0], [0, 0, -2 * v_terminal]]))
    vz = np.asarray(states.vel[:, -1, 2])
    np.testing.assert_allclose(-vz, v_terminal, rtol=1e-5)
    assert float(params.drag_kd_per_m) == pytest.approx(0.141, abs=5e-4)  # seed 000 C.4
