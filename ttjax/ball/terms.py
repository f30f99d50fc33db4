"""Named flight terms of the ball (gravity, drag, Magnus, spin decay, and the sysid library's
linear drag and spin-dependent drag, whose coefficients live in `params.extra`) and their
registry. A model sums the terms it names; `register_flight_term` adds further ones.

Adding a term, e.g. a lift with coefficient `my_lift_per_m`:

    def my_lift(params, state):
        return params.extra["my_lift_per_m"] * ..., jnp.zeros_like(state.spin)

    register_flight_term("my_lift", my_lift)       # once, at import of your module
    model = model.replace(flight_terms=model.flight_terms + ("my_lift",))
    params = params.replace(extra={**params.extra, "my_lift_per_m": jnp.float32(0.05)})

`extra` is a pytree node, so the new coefficient is traced, vmapped and differentiated like
the named fields, validated (finite) by `validate`, and saved/loaded by `save_model`/`load_model`
(a file naming the term loads once the registering module is imported).
"""

from __future__ import annotations

from typing import Callable

import jax.numpy as jnp

from ttjax.ball.state import BallModel, BallParams, BallState

FlightTerm = Callable[[BallParams, BallState], tuple[jnp.ndarray, jnp.ndarray]]

# Keeps |v| differentiable at v = 0 (the gradient of a plain norm is NaN there); the bias
# is 1e-6 m/s in speed, far below anything a camera measures.
_SPEED_EPS2 = 1e-12


def safe_norm(x: jnp.ndarray, axis: int = -1, keepdims: bool = False) -> jnp.ndarray:
    return jnp.sqrt(jnp.sum(x * x, axis=axis, keepdims=keepdims) + _SPEED_EPS2)


def _zeros(state: BallState) -> jnp.ndarray:
    return jnp.zeros_like(state.vel)


def gravity(params: BallParams, state: BallState):
    """a = (0, 0, -g)."""
    g = jnp.zeros_like(state.vel).at[..., 2].set(-params.gravity_mps2)
    return g, _zeros(state)


# Air whose velocity changes over the room (a sysid candidate, `params.extra`): a draught, a fan's or
# a ball launcher's jet, to first order about the world origin. wind(p) = wind_mps + G p, G (3, 3)
# row-major in 1/s.
WIND_GRADIENT = "wind_gradient_per_s"


def air_velocity(params: BallParams, state: BallState) -> jnp.ndarray:
    """The air's velocity at the ball, m/s: `params.wind_mps`, plus G pos where
    `params.extra[WIND_GRADIENT]` holds G (absent: the same everywhere)."""
    g = params.extra.get(WIND_GRADIENT)
    if g is None:
        return params.wind_mps
    return params.wind_mps + jnp.einsum("ij,...j->...i", jnp.reshape(g, (3, 3)), state.pos)


def relative_velocity(params: BallParams, state: BallState) -> jnp.ndarray:
    """The ball's velocity relative to the air at it, m/s (what drag and lift act on)."""
    return state.vel - air_velocity(params, state)


# A flight's own drag beyond the law (a sysid latent, `params.extra`): added to drag_kd_per_m, 1/m.
# Balls differ (mass, size, surface), and so do the seam's turn to the flight and the air of a
# session; the sysid fit reads one per flight where its flights' drag does not repeat.
DRAG_KD_OFFSET = "drag_kd_offset_per_m"
# Its spread over flights (1 value, 1/m) where a fitted model found it: the envs draw each episode's
# offset from it (`params.extra`).
DRAG_KD_SCATTER = "drag_kd_scatter_per_m"
# A flight that does not repeat, as a fitted model carries it: (per-flight latent key, the key of its
# spread over flights, size), as impacts.BOUNCE_SCATTER_KEYS for the bounce.
FLIGHT_SCATTER_KEYS = ((DRAG_KD_OFFSET, DRAG_KD_SCATTER, 1),)


def drag(params: BallParams, state: BallState):
    """Quadratic drag on the velocity relative to the air: a = -Kd |v - wind| (v - wind), with
    Kd = drag_kd_per_m plus the flight's own `params.extra[DRAG_KD_OFFSET]` where present."""
    v_rel = relative_velocity(params, state)
    kd = params.drag_kd_per_m
    offset = params.extra.get(DRAG_KD_OFFSET)
    if offset is not None:
        kd = kd + offset
    return -kd * safe_norm(v_rel, keepdims=True) * v_rel, _zeros(state)


# Lift saturating with the spin ratio (a sysid candidate, `params.extra`): k_M / (1 + c S).
MAGNUS_SATURATION = "magnus_saturation"


def magnus(params: BallParams, state: BallState):
    """Magnus lift: a = k_M (w x (v - wind)). With `params.extra[MAGNUS_SATURATION]` = c >= 0 the
    lift saturates with the spin ratio S = r |w| / |v - wind|: a = k_M (w x v_rel) / (1 + c S), so
    the lift coefficient C_L, proportional to S for slow spin, levels off toward a maximum for
    fast spin, as measured for spinning spheres and table-tennis balls (absent: c = 0, linear)."""
    v_rel = relative_velocity(params, state)
    lift = params.magnus_km * jnp.cross(state.spin, v_rel)
    c = params.extra.get(MAGNUS_SATURATION)
    if c is not None:
        ratio = params.radius_m * safe_norm(state.spin, keepdims=True) / safe_norm(v_rel, keepdims=True)
        lift = lift / (1.0 + jnp.maximum(c, 0.0) * ratio)
    return lift, _zeros(state)


def spin_decay(params: BallParams, state: BallState):
    """Exponential spin decay from air torque: dw/dt = -c w."""
    return _zeros(state), -params.spin_decay_per_s * state.spin


def linear_drag(params: BallParams, state: BallState):
    """Viscous drag a = -c (v - wind), c = params.extra['linear_drag_per_s'] in 1/s (absent: 0)."""
    c = params.extra.get("linear_drag_per_s", jnp.zeros((), state.vel.dtype))
    return -c * relative_velocity(params, state), _zeros(state)


def spin_drag(params: BallParams, state: BallState):
    """Drag growing with the spin ratio S = r |w| / |v_rel| (r = params.radius_m): the quadratic
    drag's Kd becomes Kd + K_S S, i.e. a = -K_S r |w| v_rel on top of `drag`;
    K_S = params.extra['drag_spin_kd_per_m'] in 1/m (absent: 0, no spin dependence)."""
    k = params.extra.get("drag_spin_kd_per_m", jnp.zeros((), state.vel.dtype))
    return -k * params.radius_m * safe_norm(state.spin, keepdims=True) * relative_velocity(params, state), \
        _zeros(state)


FLIGHT_TERMS: dict[str, FlightTerm] = {
    "gravity": gravity,
    "drag": drag,
    "magnus": magnus,
    "spin_decay": spin_decay,
    "linear_drag": linear_drag,
    "spin_drag": spin_drag,
}


def register_flight_term(name: str, fn: FlightTerm, *, replace: bool = False) -> None:
    """Add `fn(params, state) -> (lin_acc_mps2, spin_rate_radps2)` under `name`.

    Its parameters live in `params.extra[...]`. Register before the first jit of a model
    that names the term: compiled functions are cached per BallModel, so swapping the
    function behind a name afterwards would not be seen by them (hence `replace`)."""
    if not callable(fn):
        raise TypeError(f"flight term {name!r}: {fn!r} is not callable")
    if name in FLIGHT_TERMS and FLIGHT_TERMS[name] is not fn and not replace:
        raise ValueError(f"flight term {name!r} is already registered (pass replace=True)")
    FLIGHT_TERMS[name] = fn


def derivatives(model: BallModel, params: BallParams, state: BallState):
    """(lin_acc_mps2, spin_rate_radps2): the sum of the model's flight terms."""
    if params.extra.get(WIND_GRADIENT) is not None:
        # The air's velocity at the ball once for all terms (each would compute G p again).
        params = params.replace(wind_mps=air_velocity(params, state),
                                extra={k: v for k, v in params.extra.items() if k != WIND_GRADIENT})
    acc = jnp.zeros_like(state.vel)
    spin_rate = jnp.zeros_like(state.spin)
    for name in model.flight_terms:
        a, w = FLIGHT_TERMS[name](params, state)
        acc = acc + a
        spin_rate = spin_rate + w
    return acc, spin_rate
