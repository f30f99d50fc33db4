"""The two robot modes: `servo` (a per-joint velocity servo surrogate in pure JAX) and `dynamics`
(`mjx.step` with the MJCF's intvelocity actuators).

Both take a joint-velocity command (8,) per policy step. The servo surrogate, per joint:

- a command-to-motion delay `delay_s` (the actuator's own, after the sensing/command path of
  latency.yaml): the command acts `delay_s` later, read from the env's command line by linear
  interpolation (ttjax.latency.read), so a delay that is no multiple of the physics step is exact;
  each episode draws its own delay from `delay_s` +- `delay_spread_s` (`draw_delays_s`);
- a first-order velocity lag with time constant `tau_s`: qd' = (cmd - qd) / tau;
- optionally a second-order term, natural frequency `wn_radps`: qd'' / wn^2 + tau qd' + qd = cmd
  (damping ratio tau wn / 2; wn -> inf is the first-order lag), `servo_step_2nd`;
- the actuator's speed and acceleration limits `qd_max`, `qdd_max` (None: the RobotLimits').

The defaults (ttjax/data/servo_params.json, written by ttjax.robot.fit_servo) have no delay, no
second-order term and the robot's limits (ttjax.robot.default_limits); a fitted `servo_model.json` (`ttjax
sysid-robot`, `save_servo_model`) carries them all, per joint, with its provenance.

The coupled model (`servo_model.json` format 2, `ttjax sysid-robot --coupled`, `CoupledServoParams`,
`coupled_servo_step`): the 8 joints as the PD servos they are, through the chain's inertia,
M(q) q'' = Kp (a - q) - C q' with a' = u, i.e. in velocity form v'' = M(q)^-1 (Kp (u - v) - C v') (v = q'),
M(q) the MJCF's (ttjax.robot.inertia; the rally env's at each policy step's start pose), u the delayed command slew-limited to
`slew_qdd_max` and clipped to `qd_max`; per joint kp, C, the delay and its spread, the slew and the speed
clip. The delay line is the same as the per-joint model's.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import jax
import jax.numpy as jnp
from flax import struct

from ttjax.errors import InputError
from ttjax.robot.limits import JOINT_NAMES

SERVO_PARAMS_PATH = Path(__file__).resolve().parent.parent / "data" / "servo_params.json"
SERVO_MODEL_FORMAT = "ttjax.servo_model/1"
COUPLED_MODEL_FORMAT = "ttjax.servo_model/2"
DELAY_SPREAD_CLIP = 4.0      # per-episode delay draws stay within mean +- this many spreads
COUPLED_SUBSTEP_S = 0.00125  # coupled_servo_step's sub-steps are at most this long (s): 4 per 4 ms tick, 4.44 ms step
COUPLED_TERMS = 8            # its series per sub-step (exact for a held input to (|A| h)^9 / 9!, < 3e-8 at |A| h 0.6)


@struct.dataclass
class ServoParams:
    """Per-joint servo surrogate, arrays (8,) in JOINT_NAMES order (s, rad/s or m/s, rad/s^2 or m/s^2).

    tau_s: first-order time constant (s); delay_s, delay_spread_s: command-to-motion delay mean and
    per-episode spread (s; None: 0); qd_max, qdd_max: actuator limits (None: the RobotLimits');
    wn_radps: second-order natural frequency (rad/s; None: first order everywhere, 0 for one joint:
    first order on that joint)."""
    tau_s: jnp.ndarray
    delay_s: jnp.ndarray | None = None
    delay_spread_s: jnp.ndarray | None = None
    qd_max: jnp.ndarray | None = None
    qdd_max: jnp.ndarray | None = None
    wn_radps: jnp.ndarray | None = None

    @property
    def has_delay(self) -> bool:
        """True when any joint has a delay or a spread (the env then reads its command line later)."""
        return any(x is not None and float(jnp.max(x)) > 0 for x in (self.delay_s, self.delay_spread_s))

    @property
    def second_order(self) -> bool:
        """True when any joint has a second-order term (servo_step_2nd, with an acceleration state)."""
        return self.wn_radps is not None and float(jnp.max(self.wn_radps)) > 0

    coupled = False


@struct.dataclass
class CoupledServoParams:
    """The coupled servo model (`coupled_servo_step`), arrays (8,) in JOINT_NAMES order.

    kp: stiffness (N/m gantry, N m/rad arm); c: velocity damping, actuator kv + joint damping (N s/m, N m s/rad);
    delay_s, delay_spread_s: command-to-motion delay mean and per-episode spread (s), as ServoParams';
    slew_qdd_max: the delayed command's slew limit (m/s^2, rad/s^2); qd_max: its speed clip (m/s, rad/s)."""
    kp: jnp.ndarray
    c: jnp.ndarray
    delay_s: jnp.ndarray
    delay_spread_s: jnp.ndarray
    slew_qdd_max: jnp.ndarray
    qd_max: jnp.ndarray

    coupled = True
    second_order = False

    @property
    def has_delay(self) -> bool:
        return float(jnp.max(self.delay_s)) > 0 or float(jnp.max(self.delay_spread_s)) > 0


# ---------------------------------------------------------------- files
def _joint_value(raw: dict, name: str, key: str, path: Path) -> float:
    """joints.<name>.<key> as a float: > 0, or >= 0 for the delays; else one InputError naming it."""
    entry = raw["joints"].get(name)
    field = f"joints.{name}.{key}"
    if not isinstance(entry, dict) or key not in entry:
        raise InputError("missing", file=str(path), field=field)
    val = entry[key]
    if not isinstance(val, (int, float)) or isinstance(val, bool) or not math.isfinite(val):
        raise InputError(f"must be a finite number, got {val!r}", file=str(path), field=field)
    may_be_zero = key in ("delay_s", "delay_spread_s")
    if val < 0 or (val == 0 and not may_be_zero):
        raise InputError(f"must be {'>=' if may_be_zero else '>'} 0, got {val!r}", file=str(path), field=field)
    return float(val)


def _load_model_format(raw: dict, path: Path) -> ServoParams:
    """ServoParams from a servo_model.json (SERVO_MODEL_FORMAT): every joint's tau_s, delay_s,
    delay_spread_s, qd_max, qdd_max and second_order (null or {"wn_radps": ...})."""
    if not isinstance(raw.get("joints"), dict):
        raise InputError("needs a mapping 'joints'", file=str(path), field="joints")
    cols = {k: [] for k in ("tau_s", "delay_s", "delay_spread_s", "qd_max", "qdd_max", "wn_radps")}
    for name in JOINT_NAMES:
        for key in ("tau_s", "delay_s", "delay_spread_s", "qd_max", "qdd_max"):
            cols[key].append(_joint_value(raw, name, key, path))
        so = raw["joints"][name].get("second_order")
        if so is None:
            cols["wn_radps"].append(0.0)
        elif isinstance(so, dict) and isinstance(so.get("wn_radps"), (int, float)) and so["wn_radps"] > 0 \
                and math.isfinite(so["wn_radps"]):
            cols["wn_radps"].append(float(so["wn_radps"]))
        else:
            raise InputError(f"must be null or {{\"wn_radps\": a number > 0}}, got {so!r}", file=str(path),
                             field=f"joints.{name}.second_order")
    f32 = lambda k: jnp.asarray(cols[k], jnp.float32)  # noqa: E731
    return ServoParams(tau_s=f32("tau_s"), delay_s=f32("delay_s"), delay_spread_s=f32("delay_spread_s"),
                       qd_max=f32("qd_max"), qdd_max=f32("qdd_max"),
                       wn_radps=f32("wn_radps") if max(cols["wn_radps"]) > 0 else None)


COUPLED_KEYS = ("kp", "c", "delay_s", "delay_spread_s", "slew_qdd_max", "qd_max")


def _load_coupled_format(raw: dict, path: Path) -> CoupledServoParams:
    """CoupledServoParams from a servo_model.json (COUPLED_MODEL_FORMAT): every joint's COUPLED_KEYS."""
    if not isinstance(raw.get("joints"), dict):
        raise InputError("needs a mapping 'joints'", file=str(path), field="joints")
    cols = {k: [_joint_value(raw, name, k, path) for name in JOINT_NAMES] for k in COUPLED_KEYS}
    return CoupledServoParams(**{k: jnp.asarray(v, jnp.float32) for k, v in cols.items()})


def load_servo_params(path: str | Path | None = None, coupled: bool = True) -> ServoParams | CoupledServoParams:
    """ServoParams from servo_params.json (the default: per-joint tau_s only) or from a fitted
    servo_model.json (`"format": "ttjax.servo_model/1"`, see `save_servo_model`); CoupledServoParams from a
    format-2 file (`"ttjax.servo_model/2"`, `save_coupled_model`) unless coupled=False (then a format-2 file
    is an InputError naming its format: for callers that step the per-joint surrogate only)."""
    path = Path(path) if path else SERVO_PARAMS_PATH
    if not path.is_file():
        raise InputError("servo parameter file not found", file=str(path))
    try:
        raw = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"not JSON ({err})", file=str(path)) from None
    if isinstance(raw, dict) and raw.get("format") == SERVO_MODEL_FORMAT:
        return _load_model_format(raw, path)
    if isinstance(raw, dict) and raw.get("format") == COUPLED_MODEL_FORMAT:
        if not coupled:
            raise InputError(f"is the coupled model ({COUPLED_MODEL_FORMAT!r}); this needs a per-joint surrogate "
                             f"({SERVO_MODEL_FORMAT!r})", file=str(path), field="format")
        return _load_coupled_format(raw, path)
    if isinstance(raw, dict) and "format" in raw:
        raise InputError(f"unknown format {raw['format']!r}, expected {SERVO_MODEL_FORMAT!r} or "
                         f"{COUPLED_MODEL_FORMAT!r}", file=str(path), field="format")
    try:
        tau = [float(raw["tau_s"][name]) for name in JOINT_NAMES]
    except (KeyError, TypeError, ValueError) as err:
        raise InputError(f"needs tau_s for every joint of {list(JOINT_NAMES)} ({err})", file=str(path),
                         field="tau_s") from None
    if min(tau) <= 0:
        raise InputError("time constants must be > 0", file=str(path), field="tau_s")
    return ServoParams(tau_s=jnp.asarray(tau, jnp.float32))


def servo_model_dict(params: ServoParams, limits, provenance: dict) -> dict:
    """The servo_model.json content of `params` (limits fill qd_max/qdd_max where params has none)."""
    import numpy as np

    n = len(JOINT_NAMES)
    get = lambda x, d: np.asarray(d if x is None else x, np.float64).reshape(n)  # noqa: E731
    tau, wn = get(params.tau_s, None), get(params.wn_radps, np.zeros(n))
    delay, spread = get(params.delay_s, np.zeros(n)), get(params.delay_spread_s, np.zeros(n))
    vmax, amax = get(params.qd_max, limits.qd_max), get(params.qdd_max, limits.qdd_max)
    joints = {}
    for i, name in enumerate(JOINT_NAMES):
        so = None if wn[i] <= 0 else {"wn_radps": float(wn[i]), "damping_ratio": float(tau[i] * wn[i] / 2)}
        joints[name] = {"tau_s": float(tau[i]), "delay_s": float(delay[i]), "delay_spread_s": float(spread[i]),
                        "qd_max": float(vmax[i]), "qdd_max": float(amax[i]), "second_order": so}
    return {"format": SERVO_MODEL_FORMAT,
            "model": "per joint: the command acts delay_s later (each episode draws delay_s + delay_spread_s N(0,1), "
                     "clipped to [0, delay_s + 4 delay_spread_s]); qd' = (clip(cmd, qd_max) - qd) / tau_s, or with "
                     "second_order qd''/wn^2 + tau_s qd' + qd = clip(cmd, qd_max) (damping_ratio = tau_s wn / 2, "
                     "derived, not read); |qd'| <= qdd_max, |qd| <= qd_max",
            "units": {"tau_s": "s", "delay_s": "s", "delay_spread_s": "s", "qd_max": "m/s (gantry), rad/s (arm)",
                      "qdd_max": "m/s^2 (gantry), rad/s^2 (arm)", "wn_radps": "rad/s"},
            "joints": joints, "provenance": provenance}


def save_servo_model(path: str | Path, params: ServoParams, limits, provenance: dict) -> None:
    """Write `params` as servo_model.json (atomically)."""
    from ttjax.runs import write_json

    write_json(path, servo_model_dict(params, limits, provenance))


def coupled_model_dict(params: CoupledServoParams, provenance: dict, per_joint_extra: dict | None = None) -> dict:
    """The format-2 servo_model.json content of `params`; per_joint_extra {joint: {...}} adds reported (not read)
    values to each joint's entry (e.g. the gains over the MJCF's, the folds' delays)."""
    import numpy as np

    joints = {}
    for i, name in enumerate(JOINT_NAMES):
        joints[name] = {k: float(np.asarray(getattr(params, k))[i]) for k in COUPLED_KEYS}
        joints[name].update((per_joint_extra or {}).get(name, {}))
    return {"format": COUPLED_MODEL_FORMAT,
            "model": "all joints at once: M(q) q'' = kp (a - q) - c q', a' = u (in velocity form v'' = M(q)^-1 (kp (u - v) "
                     "- c v')), M(q) the joint-space inertia of assets/irb120t_gantry.xml (armature included; "
                     "ttjax.robot.inertia; the rally env takes it at each policy step's start pose), u the command acting delay_s later (each "
                     "episode draws delay_s + delay_spread_s N(0,1), clipped to [0, delay_s + 4 delay_spread_s]), "
                     "slew-limited to slew_qdd_max and clipped to qd_max; hard stops at the joint range. Read: "
                     + ", ".join(COUPLED_KEYS) + "; the other entries are reported only",
            "units": {"kp": "N/m (gantry), N m/rad (arm)", "c": "N s/m (gantry), N m s/rad (arm)", "delay_s": "s",
                      "delay_spread_s": "s", "slew_qdd_max": "m/s^2 (gantry), rad/s^2 (arm)",
                      "qd_max": "m/s (gantry), rad/s (arm)"},
            "joints": joints, "provenance": provenance}


def save_coupled_model(path: str | Path, params: CoupledServoParams, provenance: dict,
                       per_joint_extra: dict | None = None) -> None:
    """Write `params` as a format-2 servo_model.json (atomically)."""
    from ttjax.runs import write_json

    write_json(path, coupled_model_dict(params, provenance, per_joint_extra))


# ---------------------------------------------------------------- delays
def draw_delays_s(key, params: ServoParams) -> jnp.ndarray:
    """One episode's command-to-motion delays (8,) s: mean + spread N(0, 1), clipped to
    [0, mean + DELAY_SPREAD_CLIP spread]."""
    mean = jnp.zeros_like(params.tau_s) if params.delay_s is None else params.delay_s
    if params.delay_spread_s is None:
        return mean
    draw = mean + params.delay_spread_s * jax.random.normal(key, mean.shape, jnp.float32)
    return jnp.clip(draw, 0.0, mean + DELAY_SPREAD_CLIP * params.delay_spread_s)


def max_delay_s(params: ServoParams) -> float:
    """The longest delay any episode draws (s): what a command line must hold on top of latency."""
    if params.delay_s is None:
        return 0.0
    spread = 0.0 if params.delay_spread_s is None else params.delay_spread_s
    return float(jnp.max(params.delay_s + DELAY_SPREAD_CLIP * spread))


def delayed_commands(cmds, delay_s, dt_s: float):
    """Commands (..., T, 8) as the servo sees them `delay_s` (..., 8) later: row i is the average
    over [t_i, t_i + dt_s] of the held command signal shifted by delay_s (linear interpolation
    between ticks, as ttjax.latency.read does); before the first row the first command holds."""
    n = cmds.shape[-2]
    lag = jnp.asarray(delay_s)[..., None, :] / dt_s                      # (..., 1, 8) ticks
    src = jnp.arange(n, dtype=jnp.float32)[:, None] - lag                # (..., T, 8)
    i0 = jnp.floor(src)
    frac = src - i0
    i0 = jnp.clip(i0.astype(jnp.int32), 0, n - 1)
    i1 = jnp.clip(i0 + 1, 0, n - 1)
    take = lambda i: jnp.take_along_axis(cmds, jnp.broadcast_to(i, cmds.shape), axis=-2)  # noqa: E731
    # Averaged over the tick: the shifted held signal is cmd[i0] for (1 - frac) and cmd[i0 + 1] for frac
    # of it, the interpolation of latency.read(hold=1).
    return jnp.where(src < 0, cmds[..., :1, :], (1.0 - frac) * take(i0) + frac * take(i1))


# ---------------------------------------------------------------- steps
def _actuator_limits(params: ServoParams, limits):
    vmax = limits.qd_max if params.qd_max is None else params.qd_max
    amax = limits.qdd_max if params.qdd_max is None else params.qdd_max
    return vmax, amax


def _limit_and_stop(limits, q, qd, qd_exact, dq_exact, vmax, amax, dt_s):
    """The limits of a servo step: velocity change clipped to amax dt_s, speed to vmax (position by
    trapezoid where clipped), and a hard stop at the joint range. -> (q_next, qd_next, clipped)."""
    max_change = amax * dt_s
    clipped = jnp.abs(qd_exact - qd) > max_change
    qd_next = jnp.clip(jnp.clip(qd_exact, qd - max_change, qd + max_change), -vmax, vmax)
    dq = jnp.where(clipped, 0.5 * (qd + qd_next) * dt_s, dq_exact)
    q_next = q + dq
    at_hi = q_next >= limits.q_max
    at_lo = q_next <= limits.q_min
    q_next = jnp.clip(q_next, limits.q_min, limits.q_max)
    # A joint that reached its limit stops there (a hard stop, not a bounce).
    stopped = (at_hi & (qd_next > 0)) | (at_lo & (qd_next < 0))
    qd_next = jnp.where(stopped, 0.0, qd_next)
    return q_next, qd_next, clipped | stopped


def servo_step(params: ServoParams, limits, q, qd, qd_cmd, dt_s):
    """One step of dt_s of the `servo` robot mode (first order) -> (q, qd).

    Exact solution of qd' = (qd_cmd - qd) / tau over dt_s for a command held constant
    (so the result does not depend on how a policy step is split into substeps), with the
    velocity change clipped to qdd_max dt_s and the speed to qd_max; position integrates the
    exact velocity curve (trapezoid where clipped) and stops at the joint limits. The delay is
    not applied here: pass the command as the servo sees it (the env's command line, or
    `delayed_commands`). Ignores wn_radps (see servo_step_2nd).
    """
    vmax, amax = _actuator_limits(params, limits)
    target = jnp.clip(qd_cmd, -vmax, vmax)
    decay = jnp.exp(-dt_s / params.tau_s)
    qd_exact = target + (qd - target) * decay
    dq_exact = target * dt_s + (qd - target) * params.tau_s * (1.0 - decay)
    q_next, qd_next, _ = _limit_and_stop(limits, q, qd, qd_exact, dq_exact, vmax, amax, dt_s)
    return q_next, qd_next


EXPM_SQUARINGS = 10          # second_order_transition: scaling and squaring of a 6th-order Taylor series
EXPM_ORDER = 6


def second_order_transition(tau_s, wn_radps, dt_s):
    """Exact discretisation over dt_s of x = [q, qd, qdd] under qd''/wn^2 + tau qd' + qd = u, u held:
    x_next = phi x + gamma u; phi (..., 3, 3), gamma (..., 3).

    The matrix exponential is taken in the balanced state [q, qd, qdd / wn] (entries ~ wn dt and
    2 zeta wn dt rather than wn^2 dt) by a Taylor series after EXPM_SQUARINGS halvings: a small
    graph that differentiates cheaply, accurate to ~1e-4 in float32 for wn dt, zeta wn dt <~ 10."""
    wn = jnp.asarray(wn_radps, jnp.float32)
    tau = jnp.broadcast_to(jnp.asarray(tau_s, jnp.float32), wn.shape)
    z, o = jnp.zeros_like(wn), jnp.ones_like(wn)
    a = jnp.stack([jnp.stack([z, o, z, z], -1), jnp.stack([z, z, wn, z], -1),
                   jnp.stack([z, -wn, -wn * wn * tau, wn], -1), jnp.stack([z, z, z, z], -1)], -2)
    a = a * (dt_s / 2.0 ** EXPM_SQUARINGS)
    term = e = jnp.eye(4, dtype=a.dtype) + a
    term = a
    for k in range(2, EXPM_ORDER + 1):
        term = term @ a / k
        e = e + term
    for _ in range(EXPM_SQUARINGS):
        e = e @ e
    # Back from the balanced state: x3 = qdd / wn.
    scale = jnp.stack([o, o, wn], -1)
    phi = e[..., :3, :3] * scale[..., :, None] / scale[..., None, :]
    return phi, e[..., :3, 3] * scale


def servo_step_2nd(params: ServoParams, limits, q, qd, qdd, qd_cmd, dt_s, transition=None):
    """One step of dt_s of a servo with a second-order term -> (q, qd, qdd); joints with wn_radps 0
    step as `servo_step` does. qdd (rad/s^2, m/s^2) is the velocity's rate of change, the extra state.

    Exact for a held command (matrix exponential, `second_order_transition`; pass `transition`
    = (phi, gamma) to reuse one), then the same speed/acceleration limits and joint stops as
    servo_step, with qdd clipped to qdd_max and zeroed where a limit or a stop bound the step."""
    vmax, amax = _actuator_limits(params, limits)
    target = jnp.clip(qd_cmd, -vmax, vmax)
    on = params.wn_radps > 0
    if transition is None:
        transition = second_order_transition(params.tau_s, jnp.where(on, params.wn_radps, 1.0), dt_s)
    phi, gamma = transition
    # x_next = phi [0, qd, qdd] + gamma target, written out (elementwise: it fuses, a batched 3x3 product does not).
    row = lambda k: phi[..., k, 1] * qd + phi[..., k, 2] * qdd + gamma[..., k] * target  # noqa: E731
    decay = jnp.exp(-dt_s / params.tau_s)
    qd_exact = jnp.where(on, row(1), target + (qd - target) * decay)
    dq_exact = jnp.where(on, row(0), target * dt_s + (qd - target) * params.tau_s * (1.0 - decay))
    qdd_exact = jnp.where(on, row(2), (target - qd_exact) / params.tau_s)
    q_next, qd_next, bound = _limit_and_stop(limits, q, qd, qd_exact, dq_exact, vmax, amax, dt_s)
    qdd_next = jnp.where(bound | (jnp.abs(qd_next) >= vmax), 0.0, jnp.clip(qdd_exact, -amax, amax))
    return q_next, qd_next, qdd_next


def coupled_substeps(dt_s: float) -> int:
    """Sub-steps of coupled_servo_step over dt_s (s): each at most COUPLED_SUBSTEP_S."""
    return max(1, math.ceil(dt_s / COUPLED_SUBSTEP_S - 1e-9))


def coupled_slew(params: CoupledServoParams, u_state, qd_cmd, dt_s: float):
    """The command's slew over dt_s: coupled_substeps(dt_s) steps of |change| <= slew_qdd_max h toward the
    (delayed) command, clipped to qd_max -> (the slewed command after each sub-step (n, 8), the last (8,))."""
    n = coupled_substeps(dt_s)
    step = params.slew_qdd_max * (dt_s / n)
    out = []
    for _ in range(n):
        u_state = jnp.clip(u_state + jnp.clip(qd_cmd - u_state, -step, step), -params.qd_max, params.qd_max)
        out.append(u_state)
    return jnp.stack(out), u_state


def coupled_servo_step(params: CoupledServoParams, limits, inertia, q, qd, qdd, u_state, qd_cmd, dt_s: float,
                       minv=None):
    """One step of dt_s of the coupled servo model -> (q, qd, qdd, u_state).

    qdd (m/s^2, rad/s^2) is the velocity's rate of change and u_state (m/s, rad/s) the slewed command, the extra
    states; qd_cmd the command as the servo sees it (after the delay: the env's command line). M(q) (ttjax.robot.
    inertia, `inertia` a ChainInertia) at the step's start pose, held over the step; or pass `minv`, M^-1 (8, 8) at
    a pose of the caller's (the rally env: the policy step's start pose, held over its substeps);
    then coupled_substeps(dt_s) sub-steps, each the slew's step and the linear system v'' = M^-1 (kp (u - v) - c v')
    for that sub-step's held u (its exponential's series to COUPLED_TERMS); the joint range's hard stops at the end
    (q clipped, qd and qdd zeroed where a joint runs into its stop)."""
    if minv is None:
        from ttjax.robot.inertia import mass_matrix, spd_inverse

        minv = spd_inverse(mass_matrix(limits.chain, inertia, q))
    mk, mc = minv * params.kp[None, :], minv * params.c[None, :]
    n = coupled_substeps(dt_s)
    h = dt_s / n
    slewed, u_state = coupled_slew(params, u_state, qd_cmd, dt_s)

    def a_times(dq, dv, da, w):       # A (dq, dv, da) + B w with B w entering the jerk row only
        return dv, da, mk @ (w - dv) - mc @ da

    for i in range(n):
        d0 = a_times(q, qd, qdd, slewed[i])
        # x + sum_k h^k / k! A^(k-1) (A x + B u), by Horner: y = d0 + (h / k) A y from k = COUPLED_TERMS down to 2.
        y = d0
        for k in range(COUPLED_TERMS, 1, -1):
            ay = a_times(*y, jnp.zeros_like(qd))
            y = tuple(a + (h / k) * b for a, b in zip(d0, ay))
        q, qd, qdd = q + h * y[0], qd + h * y[1], qdd + h * y[2]
    at_hi = q >= limits.q_max
    at_lo = q <= limits.q_min
    q = jnp.clip(q, limits.q_min, limits.q_max)
    stopped = (at_hi & (qd > 0)) | (at_lo & (qd < 0))
    return q, jnp.where(stopped, 0.0, qd), jnp.where(stopped, 0.0, qdd), u_state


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
