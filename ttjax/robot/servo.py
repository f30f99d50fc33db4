"""The two robot modes: `servo` (a per-joint first-order velocity servo in pure JAX, fitted
to the MJCF's dynamics) and `dynamics` (`mjx.step` with the MJCF's intvelocity actuators).

Both take a joint-velocity command (8,) per policy step; the servo's time constants live in
ttjax/data/servo_params.json (written by experiments/fit_servo.py, which says how).
"""

from __future__ import annotations

import json
from pathlib import Path

import jax
import jax.numpy as jnp
from flax import struct

from ttjax.errors import InputError
from ttjax.robot.limits import JOINT_NAMES

SERVO_PARAMS_PATH = Path(__file__).resolve().parent.parent / "data" / "servo_params.json"


@struct.dataclass
class ServoParams:
    """Per-joint velocity response: qd relaxes toward the command with time constant
    `tau_s` (8,) s (fitted to the dynamics mode's closed loop)."""
    tau_s: jnp.ndarray


def load_servo_params(path: str | Path | None = None) -> ServoParams:
    """ServoParams from servo_params.json (the fitted values, with their provenance)."""
    path = Path(path) if path else SERVO_PARAMS_PATH
    if not path.is_file():
        raise InputError("servo parameter file not found", file=str(path))
    try:
        raw = json.loads(path.read_text())
        tau = [float(raw["tau_s"][name]) for name in JOINT_NAMES]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise InputError(f"needs tau_s for every joint of {list(JOINT_NAMES)} ({err})", file=str(path),
                         field="tau_s") from None
    if min(tau) <= 0:
        raise InputError("time constants must be > 0", file=str(path), field="tau_s")
    return ServoParams(tau_s=jnp.asarray(tau, jnp.float32))


def servo_step(params: ServoParams, limits, q, qd, qd_cmd, dt_s):
    """One step of dt_s of the `servo` robot mode -> (q, qd).

    Exact solution of qd' = (qd_cmd - qd) / tau over dt_s for a command held constant
    (so the result does not depend on how a policy step is split into substeps), with the
    velocity change clipped to qdd_max dt_s and the speed to qd_max; position integrates the
    exact velocity curve (trapezoid where clipped) and stops at the joint limits.
    """
    target = jnp.clip(qd_cmd, -limits.qd_max, limits.qd_max)
    decay = jnp.exp(-dt_s / params.tau_s)
    qd_exact = target + (qd - target) * decay
    dq_exact = target * dt_s + (qd - target) * params.tau_s * (1.0 - decay)
    max_change = limits.qdd_max * dt_s
    clipped = jnp.abs(qd_exact - qd) > max_change
    qd_next = jnp.clip(jnp.clip(qd_exact, qd - max_change, qd + max_change), -limits.qd_max, limits.qd_max)
    dq = jnp.where(clipped, 0.5 * (qd + qd_next) * dt_s, dq_exact)
    q_next = q + dq
    at_hi = q_next >= limits.q_max
    at_lo = q_next <= limits.q_min
    q_next = jnp.clip(q_next, limits.q_min, limits.q_max)
    # A joint that reached its limit stops there (a hard stop, not a bounce).
    qd_next = jnp.where((at_hi & (qd_next > 0)) | (at_lo & (qd_next < 0)), 0.0, qd_next)
    return q_next, qd_next


def make_dynamics_data(mjx_model, q, qd=None):
    """`mjx.Data` at joint position q (and velocity qd) with the actuators' integrated
    position targets set to q, so the robot holds its pose instead of snapping to zero.

    Derived quantities (xpos, site_xpos, ...) are filled by the first `mjx.step`; read the
    paddle from q with `paddle_pose` until then (running `mjx.forward` here would cost a
    second compile of the whole pipeline)."""
    from ttjax.robot.model import mjx_module

    mjx = mjx_module()

    data = mjx.make_data(mjx_model)
    q = jnp.asarray(q, data.qpos.dtype)
    qd = jnp.zeros_like(q) if qd is None else jnp.asarray(qd, data.qvel.dtype)
    return data.replace(qpos=q, qvel=qd, act=q)


def dynamics_step(mjx_model, mjx_data, qd_cmd, n_substeps: int):
    """One policy step of the `dynamics` robot mode: set the intvelocity actuators' command
    (m/s, rad/s) and run `mjx.step` n_substeps times (one `lax.scan`).

    Returns the new `mjx.Data`; `physics_diverged(data)` tells whether it blew up (envs
    count and end those episodes rather than train on them).
    """
    from ttjax.robot.model import mjx_module

    mjx = mjx_module()

    data = mjx_data.replace(ctrl=jnp.asarray(qd_cmd, mjx_data.ctrl.dtype))

    def substep(d, _):
        return mjx.step(mjx_model, d), None

    data, _ = jax.lax.scan(substep, data, None, length=n_substeps)
    return data


def physics_diverged(mjx_data, qd_bound=1e3):
    """True when the state is NaN/inf or a joint speed is absurd (> qd_bound)."""
    finite = jnp.all(jnp.isfinite(mjx_data.qpos)) & jnp.all(jnp.isfinite(mjx_data.qvel))
    return ~finite | jnp.any(jnp.abs(mjx_data.qvel) > qd_bound)
