"""The stroke task of seed 001 (Sec. 3.2, 4.1): one stroke per episode, a one-step bandit.
`reset` draws a ball at the hitting plane and predicts its state from noisy camera frames;
`step` hits the TRUE ball with the commanded racket and flies it to the landing.

Frames. The seed's robot frame (x along the table toward the opponent, y across, z up; hitting
plane x = 0.675 m, target x = 2.55 m) is converted to the project's world frame here, at the
env's edge, and nowhere else: world = R seed + o with R a 90 deg turn about z (seed x -> world
+y, seed y -> world -x, z -> z) and o = (0, -(L/2 + 0.775 m), 0): the seed's z = 0 is the table
surface and its hitting plane lies 10 cm behind the robot's end line (ttjax/data/
stroke_tables.yaml `seed_frame` says why). The hitting plane is then the world plane
y = -1.47 m, the target (2.55, 0) is world (0, 0.405), 40.5 cm past the net. Observations,
actions, rewards and metrics are all in the seed's frame and units, so they read like the paper.

Episode. The true hitting state is one of a pool of physically launched balls (envs/
stroke_serve.py: played from the opponent's side, one bounce on the robot's half, kept if the
hitting state lies in the Table 2 column; `incoming: uniform` draws the box per coordinate
instead). Its incoming arc is flown BACKWARD from the plane with the ball model (the launch
filter makes the camera window after the bounce, so this is the ball's own free flight) and seen at the camera rate (Sec. 3.1.2, 150 Hz) with a random
frame phase and Gaussian position noise (Sec. 4.1); the hitting state is then PREDICTED from
those frames by a least-squares fit of position and velocity under the model's own
acceleration (gravity + drag + Magnus at the fitted state, spin from the spin detector), and
extrapolated to the plane. The policy sees only the prediction (normalised by the Table 2
training ranges), and the racket is placed at the predicted hitting point (Sec. 4.1: "the
predicted hitting position is the one to which the simulated racket should actually move"),
its face one ball radius (+ half the blade) behind the predicted ball centre, as at contact.

Stroke (`ideal` racket mode, seed 001): action in [-1, 1]^3 scaled to the racket speed along the
seed's x axis in [0, 2] m/s and the angles beta (about y), gamma (about z) in [-50, 50] deg; the
roll alpha about x is Eq. 16 (no effect on a disc's impact). The impact is
`ttjax.ball.paddle_impact` on the true ball with the racket's restitution and friction
(Table 1), a ball passing farther from the blade centre than its radius is a miss; the return
is flown with drag and Magnus (`ttjax.ball.step`, `fly_to_landing`) to its first table bounce.
`robot` mode: the 8-DOF robot must reach the hitting pose; see `envs/stroke_robot.py`.

Success: the first bounce after the stroke is on the opponent's half, the ball crossed the net
plane above the net before it and never touched the net, and the physics stayed finite and
resolved. Rewards Eq. 11-14 (zero vector on failure) or the 1-D Eq. 20; metrics Eq. 17-19.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from importlib import resources

import jax
import jax.numpy as jnp
import yaml

from envs.base import Env, State
from ttjax import ball, batching
from ttjax import constants as C
from ttjax.ball.integrators import fly
from ttjax.ball.terms import derivatives
from ttjax.config import bounded, choice
from ttjax.errors import InputError

STATE_KEYS = ("pos_x_m", "pos_y_m", "pos_z_m", "vel_x_mps", "vel_y_mps", "vel_z_mps",
              "spin_x_radps", "spin_y_radps", "spin_z_radps", "target_x_m", "target_y_m")
ACTION_KEYS = ("racket_speed_mps", "beta_deg", "gamma_deg")


@functools.lru_cache(maxsize=1)
def tables() -> dict:
    """ttjax/data/stroke_tables.yaml: every seed 001 number the stroke task uses, cited there."""
    return yaml.safe_load(resources.files("ttjax").joinpath("data/stroke_tables.yaml").read_text())


def _t(*path):
    node = tables()
    for p in path:
        node = node[p]
    return node


@dataclasses.dataclass(frozen=True)
class StrokeConfig:
    """The stroke env; defaults are seed 001 (Tables 1-3) and the documented choices of the yaml."""

    ranges: str = choice("training", "training", "evaluation", doc="Table 2 column the balls are drawn from")
    racket_mode: str = choice("ideal", "ideal", "robot")
    reward: str = choice("vector", "vector", "scalar", doc="Eq. 14 3-D reward or Eq. 20 1-D reward")
    racket_restitution: float = bounded(_t("table1_collision", "racket", "restitution"), lo=0.0, hi=1.0)
    racket_friction: float = bounded(_t("table1_collision", "racket", "friction"), lo=0.0)
    table_restitution: float = bounded(_t("table1_collision", "table", "restitution"), lo=0.0, hi=1.0)
    table_friction: float = bounded(_t("table1_collision", "table", "friction"), lo=0.0)
    ball_model: str = ""   # a `ttjax ball`/sysid model file; "" = ttjax.ball.gao_model() (seed 001 Eq. 1-3)
    position_noise_std_m: float = bounded(_t("observation_noise", "position_std_m"), lo=0.0)
    spin_noise_std_radps: float = bounded(_t("observation_noise", "spin_std_radps"), lo=0.0)
    observed_frames: int = bounded(_t("observation_noise", "frames"), lo=3)
    camera_rate_hz: float = bounded(float(_t("sensing", "camera_rate_hz")), lo=1.0)
    alpha_weight_k_rad: float = float(_t("alpha_weight_k_rad"))
    # Return flight: RK4 steps with impacts found inside the step; a ball not landed within
    # `flight_time_s` is a failure (the slowest Table 2 returns land in about 1 s).
    flight_dt_s: float = bounded(0.01, lo=1e-4, hi=0.02)
    flight_time_s: float = bounded(1.2, lo=0.1, hi=5.0)
    # Incoming balls (envs/stroke_serve.py): a pool of physically launched balls whose hitting
    # states lie in the Table 2 column, drawn once per config; 0 = the column's `episodes`
    # (seed 001: 10,000 training and 1000 evaluation balls). "uniform" = the box drawn
    # independently per coordinate (the earlier, unphysical sampler; kept for comparison).
    incoming: str = choice("launched", "launched", "uniform")
    pool_size: int = bounded(0, lo=0)
    pool_seed: int = 0


# ------------------------------------------------------------------ frames
_R_SEED_TO_WORLD = ((0.0, -1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))


def seed_rotation() -> jnp.ndarray:
    return jnp.asarray(_R_SEED_TO_WORLD, jnp.float32)


def seed_origin_world() -> jnp.ndarray:
    """Where the seed frame's origin is in the world frame (m)."""
    back = C.TABLE_HALF_LENGTH_M + _t("seed_frame", "end_line_seed_x_m")
    return jnp.asarray((0.0, -back, _t("seed_frame", "z_offset_m")), jnp.float32)


def seed_to_world_pos(p):
    return p @ seed_rotation().T + seed_origin_world()


def world_to_seed_pos(p):
    return (p - seed_origin_world()) @ seed_rotation()


def seed_to_world_vec(v):
    return v @ seed_rotation().T


def world_to_seed_vec(v):
    return v @ seed_rotation()


def hitting_plane_world_y() -> float:
    """The seed's virtual hitting plane p_x^b = 0.675 m as a world y (m)."""
    return float(seed_to_world_pos(jnp.asarray([_t("table2_state_ranges", "training", "pos_x_m")[0], 0, 0],
                                                jnp.float32))[1])


def state_ranges(column: str) -> jnp.ndarray:
    """Table 2 ranges as (11, 2) [lo, hi] in STATE_KEYS order (seed frame)."""
    col = _t("table2_state_ranges", column)
    return jnp.asarray([col[k] for k in STATE_KEYS], jnp.float32)


def action_ranges() -> jnp.ndarray:
    col = _t("action_ranges")
    return jnp.asarray([col[k] for k in ACTION_KEYS], jnp.float32)


def scale_action(action):
    """[-1, 1]^3 -> (racket speed m/s, beta rad, gamma rad); angles converted from Table deg."""
    lo, hi = action_ranges().T
    a = lo + (jnp.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (hi - lo)
    return a[..., 0], jnp.deg2rad(a[..., 1]), jnp.deg2rad(a[..., 2])


def _rot(axis: int, angle):
    c, s = jnp.cos(angle), jnp.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = jnp.eye(3, dtype=jnp.float32)
    m = m.at[i, i].set(c).at[j, j].set(c).at[i, j].set(-s).at[j, i].set(s)
    return m


def racket_rotation_seed(alpha, beta, gamma):
    """Racket frame in the seed frame, Rz(gamma) Ry(beta) Rx(alpha); the racket hits along its
    x axis (home: facing the opponent), so its face normal is the first column."""
    return _rot(2, gamma) @ _rot(1, beta) @ _rot(0, alpha)


def alpha_eq16(pos_y_seed_m, k_rad):
    """Eq. 16: alpha = k p_y^b / (0.5 w_t)."""
    return k_rad * pos_y_seed_m / (0.5 * C.TABLE_WIDTH_M)


# Paddle convention of ttjax.ball: face normal = rot[:, 2]. Columns (racket y, z, x) keep a
# right-handed frame whose third axis is the racket's hitting axis.
_RACKET_TO_PADDLE_AXES = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


def paddle_rotation_world(racket_rot_seed):
    return seed_rotation() @ racket_rot_seed @ jnp.asarray(_RACKET_TO_PADDLE_AXES, jnp.float32)


# ------------------------------------------------------------------ rewards and metrics
def rewards(landing_seed_xy, net_height_m, success):
    """Eq. 11-14: [r_x, r_y, r_h], zero vector on failure; also r_d (Eq. 17) and the 1-D Eq. 20.

    Eq. 20 as printed, exp(-k (||d|| - |h - 0.173|)), would pay more for a worse height; the
    text says both errors are penalties, so the two are added here.
    """
    target = jnp.asarray([_t("table2_state_ranges", "training", "target_x_m")[0],
                          _t("table2_state_ranges", "training", "target_y_m")[0]], jnp.float32)
    h_err = jnp.abs(net_height_m - _t("reward", "net_clear_height_m"))
    err = jnp.abs(landing_seed_xy - target)
    dist = jnp.linalg.norm(landing_seed_xy - target)
    ok = success.astype(jnp.float32)
    vec = ok * jnp.exp(-jnp.stack([err[0], err[1], h_err]))
    r_d = ok * jnp.exp(-dist)
    scalar = ok * jnp.exp(-_t("reward", "scalar_k") * (dist + h_err))
    return vec, r_d, scalar, dist, h_err


def summary_metrics(mean_r_d, mean_r_h, mean_success) -> dict:
    """Eq. 18, 19 in cm and the success rate, from per-ball means over the evaluation set."""
    return {"eps_d_cm": -100.0 * math.log(max(float(mean_r_d), 1e-30)),
            "eps_h_cm": -100.0 * math.log(max(float(mean_r_h), 1e-30)),
            "success_rate": float(mean_success)}


def landing(states: ball.BallState, events, dt_s):
    """First table bounce of a return flight and what happened before it (one ball)."""
    n = events.table_bounce.shape[0]
    idx = jnp.arange(n)
    landed = jnp.any(events.table_bounce)
    i_land = jnp.where(landed, jnp.argmax(events.table_bounce), n - 1)
    before = idx <= i_land
    crossed = events.net_cross & before
    i_cross = jnp.argmax(crossed)
    net_height = events.net_cross_height_m[i_cross] + C.NET_HEIGHT_M
    pos = events.table_bounce_pos[i_land]
    # With one contact resolved per step, `unresolved_contact` marks a step that held a
    # contact; only one before the first contact of the flight is a fault.
    contact = events.table_bounce | events.net_hit | events.floor_hit
    first_contact = jnp.where(jnp.any(contact), jnp.argmax(contact), n)
    faults = jnp.any(events.nonfinite & before) | jnp.any(events.unresolved_contact & (idx < first_contact))
    # Where a ball that missed the table left it: below the surface outside the side lines = wide.
    below = (states.pos[1:, 2] < 0.0) & (idx >= 0)
    i_below = jnp.argmax(below)
    wide = ~landed & jnp.any(below) & (jnp.abs(states.pos[1:, 0][i_below]) > C.TABLE_HALF_WIDTH_M)
    return dict(landed=landed, pos=pos, crossed=jnp.any(crossed), net_height_m=net_height, wide=wide,
                net_hit=jnp.any(events.net_hit & before), floor_hit=jnp.any(events.floor_hit & before),
                fault=faults | ~jnp.all(jnp.isfinite(pos)), flight_s=(i_land + 1) * dt_s)


def fly_to_landing(model, params, state: ball.BallState, n_steps: int, dt_s):
    """`landing(*ball.rollout(...))` without the steps after the flight ended: a `while_loop`
    that stops at the first table bounce, a floor hit (a ball on the floor is not returned;
    `landing` would still have counted a table bounce after it), a ball past the far end line
    flying away (it cannot land), or a non-finite state, else after `n_steps`. Under `vmap` the loop runs until the last ball of the batch ends, the
    others held; a return lands in ~0.3-0.8 s, so evaluations fly about half the steps."""
    z, z3 = jnp.float32(0.0), jnp.zeros(3, jnp.float32)
    f = jnp.bool_(False)
    acc0 = dict(landed=f, pos=z3, crossed=f, net_height_m=z, net_hit=f, floor_hit=f, fault=f,
                contact=f, below=f, below_abs_x=z, steps=jnp.int32(0), ended=f)

    def body(c):
        s, a = c
        s2, ev = ball.step(model, params, s, dt_s)
        first_cross = ev.net_cross & ~a["crossed"]
        contact = ev.table_bounce | ev.net_hit | ev.floor_hit
        below = s2.pos[2] < 0.0
        first_below = below & ~a["below"]
        finite = jnp.all(jnp.isfinite(s2.pos)) & jnp.all(jnp.isfinite(s2.vel))
        # Past the far end line and still flying away from the table: it cannot land any more.
        gone = (s2.pos[1] > C.TABLE_HALF_LENGTH_M + params.radius_m) & (s2.vel[1] > 0.0)
        a = dict(landed=ev.table_bounce, pos=jnp.where(ev.table_bounce, ev.table_bounce_pos, a["pos"]),
                 crossed=a["crossed"] | ev.net_cross,
                 net_height_m=jnp.where(first_cross, ev.net_cross_height_m + C.NET_HEIGHT_M, a["net_height_m"]),
                 net_hit=a["net_hit"] | ev.net_hit, floor_hit=a["floor_hit"] | ev.floor_hit,
                 # `landing`: non-finite up to the landing; unresolved before the first contact
                 fault=a["fault"] | ev.nonfinite | (ev.unresolved_contact & ~(a["contact"] | contact)),
                 contact=a["contact"] | contact, below=a["below"] | below,
                 below_abs_x=jnp.where(first_below | (gone & ~a["below"]), jnp.abs(s2.pos[0]), a["below_abs_x"]),
                 steps=a["steps"] + 1, ended=ev.table_bounce | ev.floor_hit | ~finite | gone)
        return s2, a

    def cond(c):
        return ~c[1]["ended"] & (c[1]["steps"] < n_steps)

    s, a = jax.lax.while_loop(cond, body, batching.batched_like(state.pos, (state, acc0)))
    # wide: outside a side line where it fell below the table top (or left past the end line)
    wide = ~a["landed"] & (a["below"] | (s.pos[1] > C.TABLE_HALF_LENGTH_M)) & (a["below_abs_x"] > C.TABLE_HALF_WIDTH_M)
    return dict(landed=a["landed"], pos=a["pos"], crossed=a["crossed"], net_height_m=a["net_height_m"],
                wide=wide, net_hit=a["net_hit"], floor_hit=a["floor_hit"],
                fault=a["fault"] | ~jnp.all(jnp.isfinite(a["pos"])), flight_s=a["steps"] * dt_s)


# ------------------------------------------------------------------ the env
METRIC_KEYS = ("success", "r_x", "r_y", "r_h", "r_d", "reward_1d", "distance_m", "height_error_m",
               "miss", "net_hit", "own_side", "long_or_wide", "wide", "no_landing", "physics_fault",
               "infeasible", "prediction_error_m")


class StrokeEnv(Env):
    """Seed 001's one-step stroke task; `reset(key)`, `step(state, action)`, vmap to batch."""

    def __init__(self, config: StrokeConfig | None = None):
        self.config = config = config or StrokeConfig()
        if config.ball_model:
            self.ball_model, params = ball.load_model(config.ball_model)
        else:
            self.ball_model, params = ball.gao_model()
        # Only the first contact after the stroke matters (the landing); a second one in the
        # same step is left unresolved on purpose, and the landing step is not a fault.
        self.ball_model = self.ball_model.replace(max_impacts_per_step=1)
        self.ball_params = params.replace(
            paddle_restitution=jnp.float32(config.racket_restitution),
            paddle_friction=jnp.float32(config.racket_friction),
            table_restitution=jnp.float32(config.table_restitution),
            table_friction=jnp.float32(config.table_friction))
        self.ranges = state_ranges(config.ranges)
        self.norm_ranges = state_ranges("training")
        self.plane_y = hitting_plane_world_y()
        self.pool = _launched_pool(self, config) if config.incoming == "launched" else None
        self.n_flight = int(math.ceil(config.flight_time_s / config.flight_dt_s))
        self.robot = None
        if config.racket_mode == "robot":
            from envs.stroke_robot import RobotRacket  # the MJX robot only when asked for

            self.robot = RobotRacket()

    # -- sizes
    @property
    def observation_size(self) -> int:
        return len(STATE_KEYS)

    @property
    def action_size(self) -> int:
        return len(ACTION_KEYS)

    @property
    def reward_size(self) -> int:
        return 3 if self.config.reward == "vector" else 1

    # -- observation model
    def normalize(self, seed_state):
        """Table 2 training ranges -> [-1, 1]; constant entries (plane, target) -> 0."""
        lo, hi = self.norm_ranges.T
        half = 0.5 * (hi - lo)
        return jnp.where(half > 0, (seed_state - 0.5 * (lo + hi)) / jnp.where(half > 0, half, 1.0), 0.0)

    def _observed_frames(self, true_world: ball.BallState, key):
        """Noisy camera positions of the incoming arc at times t_k < 0 before the plane."""
        cfg = self.config
        frame_s = 1.0 / cfg.camera_rate_hz
        k_phase, k_noise = jax.random.split(key)
        phase = jax.random.uniform(k_phase, ())
        sub = 2  # RK4 substeps per camera frame, backward in time

        def back(s, _):
            for _ in range(sub):
                s = fly(self.ball_model, self.ball_params, s, -frame_s / sub)
            return s, s.pos

        first = fly(self.ball_model, self.ball_params, true_world, -phase * frame_s)
        _, later = jax.lax.scan(back, first, None, length=cfg.observed_frames - 1)
        pos = jnp.concatenate([first.pos[None], later])
        times = -(phase + jnp.arange(cfg.observed_frames)) * frame_s
        noise = cfg.position_noise_std_m * jax.random.normal(k_noise, pos.shape)
        return times, pos + noise

    def predict_hitting_state(self, times, frames, spin_obs):
        """Least squares p(t) = p0 + v0 t + a t^2 / 2 with a = the model's acceleration at the
        fit (refined twice), extrapolated to the hitting plane. Returns a world BallState."""
        design = jnp.stack([jnp.ones_like(times), times], axis=1)
        pinv = jnp.linalg.pinv(design)
        acc = jnp.asarray([0.0, 0.0, -1.0], jnp.float32) * self.ball_params.gravity_mps2
        for _ in range(3):
            coef = pinv @ (frames - 0.5 * times[:, None] ** 2 * acc[None])
            p0, v0 = coef[0], coef[1]
            acc, _ = derivatives(self.ball_model, self.ball_params, ball.BallState(p0, v0, spin_obs))
        # time from t = 0 to the plane (Newton on the quadratic, from the linear guess)
        vy = jnp.where(jnp.abs(v0[1]) > 1e-3, v0[1], -1e-3)
        tau = (self.plane_y - p0[1]) / vy
        for _ in range(2):
            g = p0[1] + v0[1] * tau + 0.5 * acc[1] * tau ** 2 - self.plane_y
            tau = tau - g / jnp.where(jnp.abs(v0[1] + acc[1] * tau) > 1e-3, v0[1] + acc[1] * tau, -1e-3)
        pos = (p0 + v0 * tau + 0.5 * acc * tau ** 2).at[1].set(self.plane_y)
        return ball.BallState(pos=pos, vel=v0 + acc * tau, spin=spin_obs)

    # -- contract
    def reset(self, key, index=None) -> State:
        """A ball drawn from the pool (or the box); `index`: pool ball `index % pool size`
        instead of a random one (`evaluation_states` plays each evaluation ball once)."""
        cfg = self.config
        k_state, k_obs, k_spin = jax.random.split(key, 3)
        lo, hi = self.ranges.T
        if self.pool is None:
            true_seed = lo + (hi - lo) * jax.random.uniform(k_state, lo.shape)
        else:
            i = jax.random.randint(k_state, (), 0, self.pool.shape[0]) if index is None else index % self.pool.shape[0]
            ball_seed = self.pool[i]
            true_seed = jnp.concatenate([ball_seed, lo[9:]])
        true_world = ball.BallState(pos=seed_to_world_pos(true_seed[0:3]),
                                    vel=seed_to_world_vec(true_seed[3:6]),
                                    spin=seed_to_world_vec(true_seed[6:9]))
        times, frames = self._observed_frames(true_world, k_obs)
        spin_obs = true_world.spin + cfg.spin_noise_std_radps * jax.random.normal(k_spin, (3,))
        pred = self.predict_hitting_state(times, frames, spin_obs)
        pred_seed = jnp.concatenate([world_to_seed_pos(pred.pos), world_to_seed_vec(pred.vel),
                                     world_to_seed_vec(pred.spin), true_seed[9:11]])
        zero_reward = jnp.zeros((3,) if cfg.reward == "vector" else (), jnp.float32)
        return State(data=true_world, obs=self.normalize(pred_seed), reward=zero_reward,
                     done=jnp.bool_(False),
                     metrics={k: jnp.float32(0.0) for k in METRIC_KEYS},
                     info={"predicted": pred, "predicted_seed": pred_seed, "true_seed": true_seed})

    def evaluation_states(self, key, n: int) -> State:
        """The fixed evaluation set: n episodes, pool ball i for episode i (seed 001 Sec. 4.1
        and Table 2: each of the 1000 evaluation serves played once; drawing with replacement
        played about 63 % of them, some two or three times), each with its own noise key."""
        keys = jax.random.split(key, n)
        if self.pool is None:
            return jax.vmap(self.reset)(keys)
        return jax.vmap(self.reset)(keys, jnp.arange(n, dtype=jnp.int32))

    def racket(self, state: State, action):
        """The commanded racket (ideal mode) as a ttjax.ball.Paddle at the predicted hitting point."""
        speed, beta, gamma = scale_action(action)
        pred = state.info["predicted"]
        alpha = alpha_eq16(state.info["predicted_seed"][1], self.config.alpha_weight_k_rad)
        rot_seed = racket_rotation_seed(alpha, beta, gamma)
        vel = seed_to_world_vec(jnp.stack([speed, 0.0 * speed, 0.0 * speed]))
        rot = paddle_rotation_world(rot_seed)
        # At contact the ball's centre is one radius (+ half the blade) in front of the face.
        # With the blade centre AT the predicted ball centre, a tilted face put the true ball
        # behind it by the prediction error (~1 mm) half of the time: no impact, the ball flew
        # on and counted as long (52 % of balls for a 0.4/0.3 tilt).
        pad = ball.Paddle.make(pos=pred.pos, rot=rot, vel=vel)
        return pad.replace(pos=pred.pos - (self.ball_params.radius_m + pad.half_thickness_m) * rot[:, 2])

    def step(self, state: State, action) -> State:
        cfg = self.config
        paddle = self.racket(state, action)
        infeasible = jnp.bool_(False)
        if self.robot is not None:
            paddle, infeasible = self.robot.execute(paddle)
        true = state.data
        # A miss: the true ball passes the blade plane outside the disc (prediction error).
        offset = true.pos - paddle.pos
        normal = paddle.rot[:, 2]
        radial = jnp.linalg.norm(offset - jnp.dot(offset, normal) * normal)
        miss = radial > paddle.radius_m
        hit = ball.paddle_impact(self.ball_params, true, paddle)
        land = fly_to_landing(self.ball_model, self.ball_params, hit, self.n_flight, cfg.flight_dt_s)
        land_seed = world_to_seed_pos(land["pos"])
        on_opponent = land["landed"] & (land["pos"][1] > 0)
        fault = land["fault"] | ~jnp.all(jnp.isfinite(hit.vel))
        success = (on_opponent & land["crossed"] & ~land["net_hit"] & ~miss & ~fault & ~infeasible)
        vec, r_d, scalar, dist, h_err = rewards(land_seed[:2], land["net_height_m"], success)
        reward = vec if cfg.reward == "vector" else scalar
        ok = success.astype(jnp.float32)
        f32 = lambda b: jnp.asarray(b, jnp.float32)  # noqa: E731
        metrics = {
            "success": ok, "r_x": vec[0], "r_y": vec[1], "r_h": vec[2], "r_d": r_d, "reward_1d": scalar,
            "distance_m": ok * dist, "height_error_m": ok * h_err, "miss": f32(miss),
            "net_hit": f32(land["net_hit"] & ~miss),
            "own_side": f32(land["landed"] & (land["pos"][1] <= 0)),
            "long_or_wide": f32(~land["landed"] & ~land["net_hit"]),
            "wide": f32(land["wide"] & ~land["net_hit"]),
            "no_landing": f32(~land["landed"]), "physics_fault": f32(fault), "infeasible": f32(infeasible),
            "prediction_error_m": jnp.linalg.norm(state.info["predicted"].pos - true.pos),
        }
        return state.replace(reward=reward, done=jnp.bool_(True), metrics=metrics)


_POOLS: dict = {}


def _launched_pool(env: "StrokeEnv", config: StrokeConfig) -> jnp.ndarray:
    """The (pool, 9) seed-frame hitting states of launched balls, cached per incoming-ball config
    (the racket does not change them, so retraining and every Table 4 row share one pool)."""
    from envs.stroke_serve import draw_pool

    size = config.pool_size or int(_t("table2_state_ranges", config.ranges, "episodes"))
    key = (config.ranges, config.ball_model, config.table_restitution, config.table_friction,
           config.observed_frames, config.camera_rate_hz, size, config.pool_seed)
    if key not in _POOLS:
        _POOLS[key] = _disk_cached(key, lambda: draw_pool(env, _t("incoming_launch"), size,
                                                          jax.random.PRNGKey(config.pool_seed))[0])
    return _POOLS[key]


def _disk_cached(key, draw):
    """A pool is a pure function of its key, the launch ranges and the ball model: kept in
    .cache/stroke_pools/ (next to the JAX compile cache) so each run does not redraw it."""
    import hashlib
    import os
    from pathlib import Path

    import numpy as np

    from envs import stroke_serve

    src = Path(stroke_serve.__file__).read_text()
    text = repr((key, _t("incoming_launch"), _t("table2_state_ranges", key[0]), src))
    folder = Path(os.environ.get("TTJAX_CACHE", Path(__file__).resolve().parents[1] / ".cache")) / "stroke_pools"
    path = folder / (hashlib.sha1(text.encode()).hexdigest()[:16] + ".npy")
    if path.exists():
        return jnp.asarray(np.load(path))
    pool = draw()
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tmp = path.with_suffix(f".{os.getpid()}.tmp.npy")
        np.save(tmp, np.asarray(pool))
        os.replace(tmp, path)
    except OSError:
        pass  # a read-only tree only costs the redraw
    return pool


def make_env(config: StrokeConfig | None = None, **overrides) -> StrokeEnv:
    """A StrokeEnv from a config (or defaults) with field overrides; bad fields -> InputError."""
    config = config or StrokeConfig()
    try:
        return StrokeEnv(dataclasses.replace(config, **overrides))
    except TypeError as err:
        raise InputError(str(err), field="env") from None
