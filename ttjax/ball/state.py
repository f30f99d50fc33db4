"""The pytrees of ttjax.ball: ball state, parameters, model structure, paddle pose.
Every array leaf is float32, so `jit`, `vmap` and `grad` run over states and parameters alike."""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
from flax import struct

F32 = jnp.float32


def f32(x) -> jnp.ndarray:
    return jnp.asarray(x, dtype=F32)


@struct.dataclass
class BallState:
    """Ball centre position `pos` (m), velocity `vel` (m/s), angular velocity `spin` (rad/s),
    each `(..., 3)` in the world frame (REFERENCE.md: origin at the table centre, z up)."""

    pos: jnp.ndarray
    vel: jnp.ndarray
    spin: jnp.ndarray

    @classmethod
    def make(cls, pos, vel, spin=(0.0, 0.0, 0.0)) -> "BallState":
        pos, vel = f32(pos), f32(vel)
        return cls(pos=pos, vel=vel, spin=jnp.broadcast_to(f32(spin), pos.shape))


# Scalar parameter fields with their validity rule; `wind_mps` is the one (3,) field.
# Rules: "pos" > 0, "nonneg" >= 0, "unit" in [0, 1], "any" finite.
PARAM_RULES: dict[str, str] = {
    "gravity_mps2": "nonneg",
    "mass_kg": "pos",
    "radius_m": "pos",
    "drag_kd_per_m": "nonneg",
    "magnus_km": "any",
    "spin_decay_per_s": "nonneg",
    "wind_mps": "any",
    "table_restitution": "unit",
    "table_friction": "nonneg",
    "net_restitution": "unit",
    "floor_restitution": "unit",
    "floor_friction": "nonneg",
    "paddle_restitution": "unit",
    "paddle_friction": "nonneg",
}


@struct.dataclass
class BallParams:
    """Physical parameters of the ball model; every leaf a float32 array.

    gravity_mps2: magnitude of g (acts along -z).
    mass_kg, radius_m: the ball (radius sets the contact offsets; mass the energy bookkeeping).
    drag_kd_per_m: a_drag = -Kd |v_rel| v_rel, v_rel = v - wind_mps.
    magnus_km: a_magnus = k_M (w x v_rel), w in rad/s.
    spin_decay_per_s: dw/dt = -spin_decay_per_s w.
    wind_mps: (3,) air velocity.
    *_restitution: normal coefficient of restitution of each surface, in [0, 1].
    *_friction: Coulomb friction coefficient of each surface (>= 0).
    extra: `dict[str, array]` of parameters for terms added with `register_flight_term`
      (a pytree node: traced, vmapped and differentiated like the named fields).
    """

    gravity_mps2: jnp.ndarray
    mass_kg: jnp.ndarray
    radius_m: jnp.ndarray
    drag_kd_per_m: jnp.ndarray
    magnus_km: jnp.ndarray
    spin_decay_per_s: jnp.ndarray
    wind_mps: jnp.ndarray
    table_restitution: jnp.ndarray
    table_friction: jnp.ndarray
    net_restitution: jnp.ndarray
    floor_restitution: jnp.ndarray
    floor_friction: jnp.ndarray
    paddle_restitution: jnp.ndarray
    paddle_friction: jnp.ndarray
    extra: dict = struct.field(default_factory=dict)

    @classmethod
    def make(cls, *, extra: dict | None = None, **values) -> "BallParams":
        missing = [k for k in PARAM_RULES if k not in values]
        unknown = [k for k in values if k not in PARAM_RULES]
        if missing or unknown:
            raise TypeError(f"BallParams.make: missing {missing}, unknown {unknown}")
        arrays = {k: f32(v) for k, v in values.items()}
        arrays["wind_mps"] = jnp.broadcast_to(arrays["wind_mps"], (3,)) if arrays["wind_mps"].ndim == 0 \
            else arrays["wind_mps"]
        return cls(**arrays, extra={k: f32(v) for k, v in (extra or {}).items()})

    def as_dict(self) -> dict:
        """Plain floats / lists (for JSON), `extra` as its own sub-dict."""
        out = {k: jnp.asarray(getattr(self, k)).tolist() for k in PARAM_RULES}
        out["extra"] = {k: jnp.asarray(v).tolist() for k, v in self.extra.items()}
        return out


TABLE_IMPACTS = ("restitution", "coulomb")
INTEGRATORS = ("isr", "rk2", "rk4")


@dataclasses.dataclass(frozen=True)
class BallModel:
    """Structure of a ball model (static under jit; hashable).

    flight_terms: names in FLIGHT_TERMS, summed into the acceleration.
    table_impact: "restitution" (normal restitution only) or "coulomb" (restitution plus
      Coulomb friction coupling spin and tangential velocity, Nakashima et al. 2010).
    integrator: "isr" (seed 000 C.4 update), "rk2" (midpoint) or "rk4".
    dt_s: default step.
    max_impacts_per_step: contacts resolved inside one step before the rest of the step is
      flown contact-free (then `StepEvents.unresolved_contact` is set).
    post_contact_integrator: the integrator of what is left of a step after its last contact
      ("" = `integrator`). Without a contact that rest is empty, but batched code (vmap) pays for
      it in every step: the sysid fits' 16 ms RK4 steps fly it by "rk2" (half the cost, within
      ~10 um over the rest of a step).
    unroll_impacts: a speed switch, not part of the model (save_model does not write it): unroll
      the step's loop over its contacts (max_impacts_per_step > 1). Off: one compiled pass body,
      compile time flat in the budget; on a GPU each loop pass is its own kernels and loop
      control, and unrolled passes can fuse, at more compile time. The rally env sets it from
      its `speed.unroll_impacts` (experiments/bench/bgs_update.py --unroll-impacts).
    """

    flight_terms: tuple[str, ...] = ("gravity", "drag")
    table_impact: str = "restitution"
    integrator: str = "isr"
    dt_s: float = 0.0005
    max_impacts_per_step: int = 2
    post_contact_integrator: str = ""
    unroll_impacts: bool = False

    def replace(self, **kw) -> "BallModel":
        return dataclasses.replace(self, **kw)


@struct.dataclass
class Paddle:
    """The blade as a disc, at the start of a step.

    pos (3,) m: blade centre; rot (3, 3): columns are the paddle frame axes in world
    coordinates, the face normal is `rot[:, 2]` (both faces hit); vel (3,) m/s and
    ang_vel (3,) rad/s: world-frame rigid motion, held over the step; radius_m: disc radius;
    half_thickness_m: half the blade + rubber thickness.
    """

    pos: jnp.ndarray
    rot: jnp.ndarray
    vel: jnp.ndarray
    ang_vel: jnp.ndarray
    radius_m: jnp.ndarray
    half_thickness_m: jnp.ndarray

    @classmethod
    def make(cls, pos, rot=None, vel=(0.0, 0.0, 0.0), ang_vel=(0.0, 0.0, 0.0),
             radius_m=None, half_thickness_m=None) -> "Paddle":
        from ttjax.ball.params import paddle_dimensions

        radius_default, half_default = paddle_dimensions()
        return cls(pos=f32(pos), rot=f32(jnp.eye(3) if rot is None else rot), vel=f32(vel),
                   ang_vel=f32(ang_vel),
                   radius_m=f32(radius_default if radius_m is None else radius_m),
                   half_thickness_m=f32(half_default if half_thickness_m is None else half_thickness_m))
