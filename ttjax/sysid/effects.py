"""The candidate library: effects of flight, contact and sensing the loop may add to the model,
and the one differentiable measurement model (ttjax.ball flight + impacts, then the sensor) they plug into.

Every candidate lives in one superset model whose extra terms sit at neutral values
(no wind, no spin, no frame error, ...), so choosing effects is choosing which
parameters are free: masks, not recompiles. Starting values come from the
ttjax.ball presets, never from literals here.
"""

from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import ball, rotation
from ttjax import constants as C

# ------------------------------------------------------------------ parameters

SHARED, LOCAL = "shared", "local"


@dataclasses.dataclass(frozen=True)
class Slot:
    """A block of fitted numbers: `size` values, shared by all trajectories or one set per
    trajectory; [lo, hi] physical bounds; `doc` names the unit."""

    name: str
    size: int
    scope: str
    lo: float = -math.inf
    hi: float = math.inf
    doc: str = ""
    # A second screen start at a physical scale, for a slot whose neutral value can be a local
    # minimum once every trajectory's own quantities have bent to the model without it (None: the
    # neutral start only). The screen keeps whichever start fits better in-sample.
    probe: float | None = None


# Physical ranges of the air's coefficients (issue 37, item 4), for the 40 mm, 2.7 g ball (ITTF 2.3) in air
# of density 1.0-1.3 kg/m^3 (about 2,000 m up to 0 C at sea level): Kd = C_D rho A / (2 m) with the drag
# coefficient C_D in [0.2, 1.0] (a smooth sphere below the drag crisis has 0.4-0.5, e.g. White, Fluid
# Mechanics, Fig. 7.16; the seeds' balls 0.40 and 0.47, seed 001 Table 1 and seed 000 C.4), and
# k_M = C_M rho A r / (2 m) (seed 001 Eq. 3) with the lift slope C_M = C_L / S in [0, 2] (the seed's 0.6;
# sports balls' C_L is about S for S up to ~0.3, Nathan, Am. J. Phys. 76, 119 (2008)): wide enough for a ball
# and a lab, so that a fit ending at one is a stand-in, not a measurement.
_AIR_FACTOR = (1.0 * math.pi * C.BALL_RADIUS_M ** 2 / (2 * C.BALL_MASS_KG),
               1.3 * math.pi * C.BALL_RADIUS_M ** 2 / (2 * C.BALL_MASS_KG))       # rho A / (2 m), 1/m
DRAG_KD_RANGE_PER_M = (round(0.2 * _AIR_FACTOR[0], 4), round(1.0 * _AIR_FACTOR[1], 4))     # 0.0465-0.3025
MAGNUS_KM_RANGE = (0.0, round(2.0 * _AIR_FACTOR[1] * C.BALL_RADIUS_M, 5))                   # 0-0.0121 1/rad
# A ball's spin: play rarely passes 150 rev/s (~940 rad/s); the fit's spin is bounded at SPIN_MAX_RADPS in
# magnitude by a smooth map of its parameter (`bounded_spin`): the identity up to SPIN_KNEE_RADPS, then
# saturating toward the bound (a box per component would allow sqrt(3) times it along a diagonal).
SPIN_MAX_RADPS = 1000.0
SPIN_KNEE_RADPS = 800.0
ON_BOUND_FRACTION = 0.02     # a value within this fraction of a bound's range (or of the spin bound) is on it

SHARED_SLOTS = (
    Slot("drag_kd_per_m", 1, SHARED, *DRAG_KD_RANGE_PER_M,
         "quadratic drag a = -Kd |v_rel| v_rel, 1/m (C_D 0.2-1.0 in air of 1.0-1.3 kg/m^3)"),
    Slot("gravity_mps2", 1, SHARED, 5.0, 15.0, "gravity magnitude, m/s^2"),
    Slot("wind_mps", 3, SHARED, -10.0, 10.0, "air velocity in the world frame, m/s"),
    Slot("linear_drag_per_s", 1, SHARED, -5.0, 5.0, "linear drag a = -c v_rel, 1/s"),
    Slot("spin_decay_per_s", 1, SHARED, 0.0, 50.0, "dw/dt = -c w, 1/s"),
    Slot("magnus_km", 1, SHARED, *MAGNUS_KM_RANGE,
         "Magnus lift a = k_M w x v_rel, 1/rad (C_M 0-2 in air of 1.0-1.3 kg/m^3)"),
    Slot("table_restitution", 1, SHARED, 0.0, 1.0, "normal restitution of the table"),
    Slot("table_friction", 1, SHARED, 0.0, 2.0, "Coulomb friction of the table"),
    Slot("sensor_height_m", 1, SHARED, -0.5, 0.5, "sensor frame z offset (table plane height error), m"),
    Slot("sensor_tilt_rad", 2, SHARED, -0.2, 0.2, "sensor frame rotation about x and y (table tilt), rad"),
    Slot("sensor_scale", 1, SHARED, 0.8, 1.25, "sensor length scale (calibration error), 1"),
    Slot("sensor_strain", 5, SHARED, -0.05, 0.05,
         "traceless symmetric strain E of the sensor frame (e_xx, e_yy, e_xy, e_xz, e_yz; e_zz = "
         "-e_xx - e_yy): axes read at unequal scales or skewed (a stereo calibration), 1"),
    Slot("clock_rate_error", 1, SHARED, -0.05, 0.05,
         "timestamps run slow/fast: true time = t (1 + c), s per s"),
    Slot("drag_spin_kd_per_m", 1, SHARED, -1.0, 2.0,
         "drag rising with the spin ratio S = r |w| / |v_rel|: Kd(S) = Kd + K_S S, "
         "a = -K_S r |w| v_rel on top of the quadratic drag; K_S in 1/m"),
    Slot("table_restitution_slope_s_per_m", 1, SHARED, -0.5, 0.5,
         f"table restitution falling with the approach speed v_n: e = e0 - k (v_n - "
         f"{ball.TABLE_RESTITUTION_REF_MPS:g} m/s), k in s/m"),
    Slot(ball.MAGNUS_SATURATION, 1, SHARED, 0.0, 20.0,
         "Magnus lift saturating with the spin ratio S = r |w| / |v_rel|: k_M / (1 + c S), c in 1 "
         "(per unit spin ratio)"),
    Slot(ball.TABLE_GRIP, 1, SHARED, -1.0, 1.0,
         "tangential restitution of the table (Garwin): a bounce that would reach rolling leaves with "
         "slip -e_t u (e_t > 0 overshoots, < 0 falls short), 1"),
    Slot(ball.TABLE_NORMAL_OFFSET, 1, SHARED, -0.01, 0.01,
         "distance the table's normal force acts ahead of the ball's centre along its motion (a "
         "deforming contact), m", probe=0.002),
    Slot(ball.WIND_GRADIENT, 9, SHARED, -5.0, 5.0,
         "air velocity changing over the room, to first order: wind(p) = wind + G p (p in the world "
         "frame, m), G row-major 3 x 3 in 1/s"),
)
LOCAL_SLOTS = (
    Slot("pos0_m", 3, LOCAL, doc="ball centre at the first detection, m"),
    Slot("vel0_mps", 3, LOCAL, doc="velocity at the first detection, m/s"),
    Slot("spin0_radps", 3, LOCAL, -1500.0, 1500.0,
         "angular velocity at the first detection, rad/s: the parameter u of bounded_spin (the spin itself is "
         f"u up to {SPIN_KNEE_RADPS:g} rad/s, then saturates below {SPIN_MAX_RADPS:g} rad/s in magnitude)"),
    Slot(ball.TABLE_NORMAL_TILT, 2, LOCAL, -0.1, 0.1,
         "tilt of the table's effective contact normal at this trajectory's table bounces, about x and y, rad"),
    Slot(ball.TABLE_RESTITUTION_KICK, 1, LOCAL, -0.2, 0.2,
         "change of the table's normal restitution at this trajectory's table bounces beyond the law's, 1"),
    Slot(ball.TABLE_SPIN_KICK, 3, LOCAL, -300.0, 300.0,
         "spin this trajectory's table bounces add beyond the contact law, world frame, rad/s"),
    Slot(ball.DRAG_KD_OFFSET, 1, LOCAL, -0.05, 0.05,
         "this trajectory's own quadratic drag beyond the law's, added to Kd, 1/m"),
)


def _offsets(slots):
    out, k = {}, 0
    for s in slots:
        out[s.name] = slice(k, k + s.size)
        k += s.size
    return out, k


SHARED_INDEX, N_SHARED = _offsets(SHARED_SLOTS)
LOCAL_INDEX, N_LOCAL = _offsets(LOCAL_SLOTS)
# Coefficients carried in BallParams.extra (of ttjax.ball's linear_drag and spin_drag flight terms
# and its speed-dependent table restitution), and the effect that puts each into the final model.
EXTRA_SHARED = {"linear_drag_per_s": "linear_drag", "drag_spin_kd_per_m": "spin_drag",
                ball.TABLE_RESTITUTION_SLOPE: "restitution_speed", ball.MAGNUS_SATURATION: "magnus_saturation",
                ball.TABLE_GRIP: "table_grip", ball.TABLE_NORMAL_OFFSET: "table_normal_offset",
                ball.WIND_GRADIENT: "wind_field"}
# The ttjax.ball flight term each effect puts into the final model (in this order).
FLIGHT_TERM_OF = {"magnus_spin": "magnus", "spin_decay": "spin_decay", "linear_drag": "linear_drag",
                  "spin_drag": "spin_drag"}
BALL_SHARED = ("drag_kd_per_m", "gravity_mps2", "wind_mps", "spin_decay_per_s", "magnus_km", "table_restitution",
               "table_friction")


# ------------------------------------------------------------------ effects

@dataclasses.dataclass(frozen=True)
class Effect:
    """A candidate: the slots it frees, what it needs accepted first, what it models."""

    name: str
    kind: str                       # "flight" | "contact" | "sensing"
    slots: tuple[str, ...]
    requires: tuple[str, ...] = ()
    doc: str = ""
    # A random quantity of each event (a bounce that does not repeat), free per trajectory and tied
    # to nothing else: the explanation of last resort, screened only in a round where no other
    # candidate passes (any deterministic law, shared or per trajectory, is preferred).
    last_resort: bool = False


LIBRARY: tuple[Effect, ...] = (
    Effect("drag_coefficient", "flight", ("drag_kd_per_m",), doc="free quadratic drag Kd (shared)"),
    Effect("wind", "flight", ("wind_mps",), doc="constant wind, drag on v - wind (shared 3-vector)"),
    Effect("linear_drag", "flight", ("linear_drag_per_s",), doc="linear (viscous) drag term (shared)"),
    Effect("gravity", "flight", ("gravity_mps2",), doc="free gravity magnitude (shared)"),
    Effect("magnus_spin", "flight", ("spin0_radps",),
           doc="Magnus lift k_M w x v (k_M of the Gao preset) with a free spin per trajectory"),
    Effect("spin_decay", "flight", ("spin_decay_per_s",), requires=("magnus_spin",),
           doc="exponential spin decay in flight (shared)"),
    Effect("magnus_strength", "flight", ("magnus_km",), requires=("magnus_spin",),
           doc="free Magnus coefficient k_M (shared): in flight only k_M w shows, but a bounce with "
               "friction sees the spin itself"),
    Effect("spin_drag", "flight", ("drag_kd_per_m", "drag_spin_kd_per_m"), requires=("magnus_spin",),
           doc="drag coefficient linear in the spin ratio S = r |w| / |v_rel| (a spinning ball's wake is "
               "larger): Kd(S) = Kd + K_S S, both shared; with K_S = 0 it is drag_coefficient"),
    Effect("magnus_saturation", "flight", (ball.MAGNUS_SATURATION,), requires=("magnus_spin",),
           doc="Magnus lift saturating with the spin ratio, k_M / (1 + c S), c shared: the lift coefficient "
               "of a fast-spinning ball levels off (a bounce spins a ball up far more than a launcher or "
               "a stroke's follow-through may); with c = 0 it is the linear lift"),
    Effect("wind_field", "flight", (ball.WIND_GRADIENT,), requires=("wind",),
           doc="air moving unevenly over the room (a draught, a fan's or a ball launcher's jet): the "
               "wind varies linearly with position, wind(p) = wind + G p, G (3 x 3) shared; with G = 0 "
               "it is the uniform wind. Screened once a uniform wind is in: with its 9 numbers free "
               "from the start it stood in for the table's friction on the MPI throws"),
    Effect("table_restitution", "contact", ("table_restitution",), doc="free normal restitution (shared)"),
    Effect("restitution_speed", "contact", ("table_restitution", ball.TABLE_RESTITUTION_SLOPE),
           doc="table restitution linear in the approach speed (harder bounces lose more), e0 and the "
               "slope both shared; with slope 0 it is table_restitution"),
    Effect("table_friction", "contact", ("table_friction",),
           doc="Coulomb table friction coupling spin and tangential speed (shared)"),
    Effect("table_grip", "contact", (ball.TABLE_GRIP,), requires=("table_friction",),
           doc="tangential restitution of the table (grip-slip, shared): a bounce that reaches rolling "
               "overshoots it, the ball leaves with more spin and less speed along the table than "
               "Coulomb friction allows; with e_t = 0 it is the rolling cap"),
    Effect("table_normal_offset", "contact", (ball.TABLE_NORMAL_OFFSET,), requires=("table_friction",),
           doc="the table's normal force acts a distance D ahead of the ball's centre (the contact "
               "deforms; Cross 2005), shared: its torque opposes the spin friction gives, so a bounce "
               "takes more speed along the table and leaves less spin than a rigid shell's; with D = 0 "
               "it is the rigid contact"),
    Effect("bounce_scatter", "contact", (ball.TABLE_NORMAL_TILT, ball.TABLE_RESTITUTION_KICK), last_resort=True,
           doc="the bounce does not repeat: each trajectory's table bounces turn about their own tilt of "
               "the contact normal and keep their own share of the normal speed (2 angles and a restitution "
               "change per trajectory; a ball not quite round, its seam, an uneven table), so the rebound's "
               "direction and speed scatter from throw to throw about the law. Nothing before a bounce shows "
               "it, so the forecast keeps the mean law; the fitted spreads go into the ball model for the envs "
               "to randomise"),
    Effect("bounce_spin_scatter", "contact", (ball.TABLE_SPIN_KICK,), requires=("magnus_spin",), last_resort=True,
           doc="the bounce's spin does not repeat: each trajectory's table bounces add their own spin beyond the "
               "contact law's (3 components per trajectory; where the seam and the table's surface meet the ball), so "
               "the lift and drag after a bounce scatter from throw to throw. Nothing before a bounce shows it, so the "
               "forecast keeps the mean law; the fitted spread goes into the ball model for the envs to randomise"),
    Effect("drag_scatter", "flight", (ball.DRAG_KD_OFFSET,), last_resort=True,
           doc="the drag does not repeat: each trajectory's flight has its own quadratic drag beyond the law's (1 per "
               "trajectory: the balls of a launcher's feed differ in mass, size and surface, the seam turns its own way "
               "to the flight, the air changes between sessions), so the flights' deceleration scatters from throw to "
               "throw about the law. The forecast keeps the law: a drag read from the early flight alone is too loose "
               "to forecast with (a per-throw drag read there took the MPI forecast from 34 to 57 mm, diag NOTES); the "
               "fitted spread goes into the ball model for the envs to randomise"),
    Effect("table_height", "sensing", ("sensor_height_m",),
           doc="sensor frame offset along z: the table plane is not where the data say"),
    Effect("table_tilt", "sensing", ("sensor_tilt_rad",), doc="sensor frame tilted about x/y"),
    Effect("sensor_scale", "sensing", ("sensor_scale",), doc="sensor length scale error"),
    Effect("sensor_strain", "sensing", ("sensor_scale", "sensor_strain"),
           doc="sensor frame stretched unequally along its axes or skewed: sensed = scale (I + E) R p, "
               "E symmetric and traceless (with E = 0 it is sensor_scale); the antisymmetric half of a "
               "skew is a rotation (table_tilt)"),
    Effect("clock_rate", "sensing", ("clock_rate_error",),
           doc="timestamps run fast/slow (latency growing along the flight)"),
)
EFFECTS = {e.name: e for e in LIBRARY}


# The flight terms of linear_drag and spin_drag are ttjax.ball's own (ttjax/ball/terms.py), so a
# fitted ball_model.json naming them loads wherever ttjax.ball does (envs, `ttjax ball --model`).

# ------------------------------------------------------------------ the model

@dataclasses.dataclass(frozen=True)
class ModelSpec:
    """Static description of the superset measurement model (hashable, one compile)."""

    model: ball.BallModel
    n_steps: int
    dt_s: float


def superset_model(base_model: ball.BallModel, dt_s: float, duration_s: float, contacts_per_step: int = 1) -> ModelSpec:
    terms = tuple(dict.fromkeys(base_model.flight_terms + ("gravity", "drag", "magnus", "spin_decay",
                                                          "linear_drag", "spin_drag")))
    # A Coulomb bounce with zero friction is the restitution-only bounce, so one model serves both.
    # One contact per step is all a fit step of a few ms can hold (a bounce lasts one step). The
    # rest of a step after its contact is flown by the midpoint rule: vmapped over trajectories,
    # every step pays for that flight, and RK4 there doubled the cost of a fit iteration.
    model = base_model.replace(flight_terms=terms, table_impact="coulomb", integrator="rk4", dt_s=dt_s,
                               max_impacts_per_step=contacts_per_step, post_contact_integrator="rk2")
    # Step counts rounded up to a multiple of 16: data sets a few frames longer or shorter share
    # one compiled rollout.
    n_steps = int(math.ceil(duration_s / dt_s)) + 2
    return ModelSpec(model, n_steps + (-n_steps) % 16, dt_s)


def base_vectors(base_params: ball.BallParams, magnus_km: float):
    """(shared0 (N_SHARED,), fixed physical params) for the starting model."""
    shared = np.zeros(N_SHARED, np.float32)
    for name in BALL_SHARED:
        shared[SHARED_INDEX[name]] = np.asarray(getattr(base_params, name), np.float32).reshape(-1)
    # The starting bounce is restitution-only: its friction is the neutral zero of the superset.
    shared[SHARED_INDEX["table_friction"]] = 0.0
    shared[SHARED_INDEX["magnus_km"]] = magnus_km
    shared[SHARED_INDEX["sensor_scale"]] = 1.0
    fixed = base_params.replace(magnus_km=jnp.float32(magnus_km))
    return shared, fixed


def bounds():
    lo = np.concatenate([np.full(s.size, s.lo) for s in SHARED_SLOTS]).astype(np.float32)
    hi = np.concatenate([np.full(s.size, s.hi) for s in SHARED_SLOTS]).astype(np.float32)
    llo = np.concatenate([np.full(s.size, s.lo) for s in LOCAL_SLOTS]).astype(np.float32)
    lhi = np.concatenate([np.full(s.size, s.hi) for s in LOCAL_SLOTS]).astype(np.float32)
    return lo, hi, llo, lhi


def ball_params(fixed: ball.BallParams, shared) -> ball.BallParams:
    values = {name: shared[SHARED_INDEX[name]].reshape(()) if SHARED_INDEX[name].stop - SHARED_INDEX[name].start == 1
              else shared[SHARED_INDEX[name]] for name in BALL_SHARED}
    extra = dict(fixed.extra)
    for name in EXTRA_SHARED:
        block = shared[SHARED_INDEX[name]]
        extra[name] = block.reshape(()) if block.shape[-1] == 1 else block
    return fixed.replace(**values, extra=extra)


def _rotation(tilt):
    """Small-angle-exact rotation about x then y (Rodrigues on the rotation vector)."""
    return rotation.rotvec_to_mat(jnp.array([tilt[0], tilt[1], 0.0]))


def bounded_spin(u, xp=jnp):
    """The spin (..., 3) of spin parameters u (..., 3): u itself up to SPIN_KNEE_RADPS in magnitude, above it
    the magnitude K + (W - K) tanh((|u| - K) / (W - K)) (W = SPIN_MAX_RADPS; value and first two derivatives
    continuous at the knee), so no fit can leave a spin above W, and spins under the knee are the parameter's
    bits (the launcher reports' spins are all under it). xp: jnp (in the model) or np."""
    k, w = SPIN_KNEE_RADPS, SPIN_MAX_RADPS
    s = xp.sqrt(xp.sum(u * u, axis=-1, keepdims=True) + 1e-12)
    over = xp.maximum(s - k, 0.0)
    mag = k + (w - k) * xp.tanh(over / (w - k))
    return xp.where(s <= k, u, u * (mag / s))


def unbounded_spin(w):
    """The spin parameter (..., 3) of spins w (..., 3) (numpy; the inverse of bounded_spin, a spin at or
    above the bound taken just under it): for starts read off the data."""
    w = np.asarray(w, np.float64)
    k, top = SPIN_KNEE_RADPS, SPIN_MAX_RADPS
    s = np.sqrt(np.sum(w * w, axis=-1, keepdims=True) + 1e-12)
    frac = np.clip((s - k) / (top - k), 0.0, 0.999)
    mag = k + (top - k) * np.arctanh(frac)
    return np.where(s <= k, w, w * (mag / s))


def physical_local(local, toss=None) -> np.ndarray:
    """Per-trajectory quantities (N, p) as the model uses them (numpy): the spin slot through bounded_spin,
    and 0 on a toss (`toss` (N,) bool: no spin is read there). What the report and fit.npz give."""
    out = np.array(local, np.float64, copy=True)
    sl = LOCAL_INDEX["spin0_radps"]
    out[:, sl] = bounded_spin(out[:, sl], np)
    if toss is not None:
        out[np.asarray(toss, bool), sl] = 0.0
    return out


def make_predict(spec: ModelSpec, fixed: ball.BallParams):
    """predict(shared, local, t_s (L,), spin_read (L,) or None) -> (positions (L, 3) in the sensor frame, time
    of the first table bounce (inf if none), any non-finite state) through ttjax.ball.rollout. The spin is
    bounded_spin of its slot, and 0 where spin_read (a trajectory's constant flag) is 0: a toss."""
    model, n_steps, dt = spec.model, spec.n_steps, spec.dt_s

    def predict(shared, local, t_s, spin_read=None):
        params = ball_params(fixed, shared)
        # every scatter latent of the trajectory (ball.SCATTER_KEYS; 0 where its effect is not free)
        params = params.replace(extra={**params.extra, **{
            latent: local[LOCAL_INDEX[latent]] if size > 1 else local[LOCAL_INDEX[latent]][0]
            for latent, _, size in ball.SCATTER_KEYS}})
        spin0 = bounded_spin(local[LOCAL_INDEX["spin0_radps"]])
        if spin_read is not None:
            spin0 = jnp.where(spin_read[0] > 0, spin0, 0.0)
        state0 = ball.BallState(pos=local[LOCAL_INDEX["pos0_m"]], vel=local[LOCAL_INDEX["vel0_mps"]], spin=spin0)
        states, events = ball.rollout(model, params, state0, n_steps, dt)
        # Timestamps of a clock running at rate (1 + c) put the ball at t (1 + c).
        t_true = t_s * (1.0 + shared[SHARED_INDEX["clock_rate_error"]][0])
        # The step index and the offset into it come from one grid array: computing floor(t / dt)
        # and t - k dt separately lets XLA's fast math disagree on k at t = (k + 1/2) dt.
        grid = jnp.arange(n_steps, dtype=t_true.dtype) * dt
        k = jnp.clip(jnp.searchsorted(grid, t_true, side="right") - 1, 0, n_steps - 1)
        tau = t_true - grid[k]
        # Sample between grid states by a second-order Taylor step from the nearer one, never
        # across a bounce: within a 4 ms step that is exact to ~1 um (jerk dt^3 / 6).
        bounced = events.table_bounce[k] | events.floor_hit[k] | events.net_hit[k]
        t_event = jnp.where(events.table_bounce[k], events.table_bounce_time_s[k],
                            jnp.where(events.floor_hit[k], events.floor_hit_time_s[k], events.net_hit_time_s[k]))
        use_next = jnp.where(bounced, tau > t_event, tau > 0.5 * dt)
        j = k + use_next.astype(jnp.int32)
        h = jnp.where(use_next, tau - dt, tau)
        acc = jax.vmap(lambda s: ball.derivatives(model, params, s)[0])(states)
        pos = states.pos[j] + states.vel[j] * h[:, None] + 0.5 * acc[j] * (h * h)[:, None]
        rot = _rotation(shared[SHARED_INDEX["sensor_tilt_rad"]])
        scale = shared[SHARED_INDEX["sensor_scale"]][0]
        offset = jnp.zeros(3).at[2].set(shared[SHARED_INDEX["sensor_height_m"]][0])
        e = shared[SHARED_INDEX["sensor_strain"]]
        strain = jnp.array([[e[0], e[2], e[3]], [e[2], e[1], e[4]], [e[3], e[4], -e[0] - e[1]]])
        sensed = scale * (pos @ rot.T) @ (jnp.eye(3) + strain) + offset
        step_start = jnp.arange(n_steps, dtype=t_s.dtype) * dt
        bounce_at = jnp.where(events.table_bounce, step_start + events.table_bounce_time_s, jnp.inf)
        first_bounce_s = jnp.min(bounce_at) / (1.0 + shared[SHARED_INDEX["clock_rate_error"]][0])
        return sensed, first_bounce_s, jnp.any(events.nonfinite)

    return predict


def make_residual(spec: ModelSpec, fixed: ball.BallParams):
    predict = make_predict(spec, fixed)

    def residual(shared, local, data_i):
        sensed, _, blew_up = predict(shared, local, data_i["t_s"], data_i.get("spin_read"))
        # Blown-up physics must never look like a good fit: NaN residuals are counted and rejected.
        return jnp.where(blew_up, jnp.nan, sensed - data_i["pos_m"])

    return residual


def law_effects(effects: tuple[str, ...]) -> tuple[str, ...]:
    """`effects` without its explanations of last resort (Effect.last_resort): the laws they describe."""
    return tuple(e for e in effects if not EFFECTS[e].last_resort)


def free_masks(effects: tuple[str, ...]):
    """(free_shared (N_SHARED,), free_local (N_LOCAL,)) bool for a set of accepted effects."""
    fs = np.zeros(N_SHARED, bool)
    fl = np.zeros(N_LOCAL, bool)
    fl[LOCAL_INDEX["pos0_m"]] = True
    fl[LOCAL_INDEX["vel0_mps"]] = True
    for name in effects:
        for slot in EFFECTS[name].slots:
            if slot in SHARED_INDEX:
                fs[SHARED_INDEX[slot]] = True
            else:
                fl[LOCAL_INDEX[slot]] = True
    return fs, fl


def n_parameters(effects: tuple[str, ...], n_trajectories: int) -> int:
    fs, fl = free_masks(effects)
    return int(fs.sum() + n_trajectories * fl.sum())


def final_ball_model(spec: ModelSpec, base_model: ball.BallModel, effects: tuple[str, ...]) -> ball.BallModel:
    """The ball model the envs load: only the terms the accepted effects need."""
    terms = list(base_model.flight_terms)
    for effect, term in FLIGHT_TERM_OF.items():
        if effect in effects:
            terms.append(term)
    impact = "coulomb" if "table_friction" in effects else base_model.table_impact
    return base_model.replace(flight_terms=tuple(dict.fromkeys(terms)), table_impact=impact)


# The per-trajectory latents of the scatters of last resort (Effect.last_resort: the bounce's, the flight's
# drag): the `params.extra` key a fitted model carries each one's spread under (ball.SCATTER_KEYS), and the
# fit sd under which a trajectory's flight fixed it.
_SEEN_SD = {ball.TABLE_NORMAL_TILT: 0.01, ball.TABLE_RESTITUTION_KICK: 0.02, ball.TABLE_SPIN_KICK: 20.0,
            ball.DRAG_KD_OFFSET: 0.005}
SCATTER_SLOTS = {latent: (spread, _SEEN_SD[latent]) for latent, spread, _ in ball.SCATTER_KEYS}


def scatter(local, local_sd, slot: str) -> np.ndarray:
    """The spread (slot size,) of a per-trajectory scatter latent `slot` (SCATTER_SLOTS) about the laws'
    0, per component: its root mean square over the trajectories whose flight (or bounce) fixed that
    component (a fit sd under the slot's bar), less what each one's own fit uncertainty adds; 0 where
    no trajectory's did."""
    sl = LOCAL_INDEX[slot]
    value = np.asarray(local, np.float64)[:, sl]
    noise = np.asarray(local_sd, np.float64)[:, sl] if local_sd is not None else np.zeros_like(value)
    noise = np.where(np.isfinite(noise), noise, np.inf)
    seen = noise < SCATTER_SLOTS[slot][1]         # per component: spin along the flight shows no lift
    count = seen.sum(0)
    ms = np.where(seen, value ** 2 - noise ** 2, 0.0).sum(0) / np.maximum(count, 1)
    return np.where(count > 0, np.sqrt(np.clip(ms, 0.0, None)), 0.0)


def normal_scatter(local, local_sd) -> np.ndarray:
    """The spread (2,) rad of the per-trajectory contact-normal tilts (bounce_scatter) about the laws'
    normal (tilt 0): `scatter` of ball.TABLE_NORMAL_TILT."""
    return scatter(local, local_sd, ball.TABLE_NORMAL_TILT)


def scatter_slots(effects: tuple[str, ...]) -> list[str]:
    """The scatter latents (SCATTER_SLOTS) that `effects` free."""
    return [slot for name in effects for slot in EFFECTS[name].slots if slot in SCATTER_SLOTS]


def final_ball_params(base_params: ball.BallParams, fixed: ball.BallParams, shared,
                      effects: tuple[str, ...], local=None, local_sd=None) -> ball.BallParams:
    """Fitted physical values in BallParams; terms not accepted keep the starting model's values.
    With bounce_scatter / bounce_spin_scatter / drag_scatter, `local` (and `local_sd`) give the bounces' own
    normal tilts, restitution and spin changes and the flights' own drag about the laws: the model carries their
    spreads (TABLE_NORMAL_SCATTER, TABLE_RESTITUTION_SCATTER, TABLE_SPIN_SCATTER, DRAG_KD_SCATTER), for the envs
    to draw each episode's bounce and drag from (about the fitted laws, which the forecast tested)."""
    params = ball_params(fixed, jnp.asarray(shared))
    extra = {name: params.extra[name] for name, effect in EXTRA_SHARED.items() if effect in effects}
    if local is not None:
        for slot in scatter_slots(effects):
            value = scatter(local, local_sd, slot)
            extra[SCATTER_SLOTS[slot][0]] = jnp.asarray(value if len(value) > 1 else value[0], jnp.float32)
    if "magnus_spin" not in effects:
        params = params.replace(magnus_km=base_params.magnus_km)
    if "table_friction" not in effects:
        params = params.replace(table_friction=base_params.table_friction)
    return params.replace(extra=extra)
