"""Contact-free flight over one (sub-)step: the i-S2R explicit update of seed 000 C.4 and RK4.
`step` calls these between impacts with the sub-step lengths it finds."""

from __future__ import annotations

import jax.numpy as jnp

from ttjax.ball.state import BallModel, BallParams, BallState
from ttjax.ball.terms import derivatives


def isr_step(model: BallModel, params: BallParams, state: BallState, dt_s) -> BallState:
    """Seed 000 C.4 exactly: a at the start, x' = x + dt (v + dt a / 2), v' = v + dt a
    (the spin is advanced the same way as the velocity)."""
    acc, spin_rate = derivatives(model, params, state)
    return BallState(pos=state.pos + dt_s * (state.vel + dt_s * acc / 2),
                     vel=state.vel + dt_s * acc,
                     spin=state.spin + dt_s * spin_rate)


def rk2_step(model: BallModel, params: BallParams, state: BallState, dt_s) -> BallState:
    """Explicit midpoint rule: the derivatives at the start and at the half-step state."""
    acc, spin_rate = derivatives(model, params, state)
    half = BallState(pos=state.pos + 0.5 * dt_s * state.vel, vel=state.vel + 0.5 * dt_s * acc,
                     spin=state.spin + 0.5 * dt_s * spin_rate)
    acc_mid, spin_rate_mid = derivatives(model, params, half)
    return BallState(pos=state.pos + dt_s * half.vel, vel=state.vel + dt_s * acc_mid,
                     spin=state.spin + dt_s * spin_rate_mid)


def rk4_step(model: BallModel, params: BallParams, state: BallState, dt_s) -> BallState:
    """Classical 4th-order Runge-Kutta on (pos, vel, spin)."""

    def f(s: BallState):
        acc, spin_rate = derivatives(model, params, s)
        return s.vel, acc, spin_rate

    def shifted(s: BallState, k, h):
        return BallState(pos=s.pos + h * k[0], vel=s.vel + h * k[1], spin=s.spin + h * k[2])

    k1 = f(state)
    k2 = f(shifted(state, k1, dt_s / 2))
    k3 = f(shifted(state, k2, dt_s / 2))
    k4 = f(shifted(state, k3, dt_s))
    comb = [(a + 2 * b + 2 * c + d) / 6 for a, b, c, d in zip(k1, k2, k3, k4)]
    return shifted(state, comb, dt_s)


INTEGRATOR_FNS = {"isr": isr_step, "rk2": rk2_step, "rk4": rk4_step}


def fly(model: BallModel, params: BallParams, state: BallState, dt_s, integrator: str = "") -> BallState:
    """Advance `state` by `dt_s` with no contacts, using `integrator` ("" = the model's)."""
    return INTEGRATOR_FNS[integrator or model.integrator](model, params, state, jnp.asarray(dt_s, state.pos.dtype))
