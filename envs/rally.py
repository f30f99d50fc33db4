"""The i-Sim2Real rally env (seed 000): an 8-DOF robot in MJX returns thrown balls, vectorized.

Robot (`servo`: ttjax.robot.servo_step, the paddle pose by mjx.kinematics or, with `kinematics: chain`
as the shipped configs run, by the plain-array chain of the same MJCF; `dynamics`: mjx.step), ball by
ttjax.ball meeting the paddle at every substep, observations and commands through Table 4 latency.

Physics step. The policy runs at 75 Hz (seed 000 D.2); each policy step is `substeps` physics
steps, default 3 (4.44 ms, 225 Hz). Why 3: the arm's own command loop is EGM at ~248 Hz (4.0 ms,
seed 000 D.1), so 4.44 ms resolves what the real servo sees; the ball finds its impacts inside a
step at their time of contact (ttjax.ball), so the ball does not need small steps to avoid
tunnelling; the paddle moves < 3 cm and turns < 3 deg per step at full speed, so holding its
velocity over a step is accurate; and `mjx.step` of the MJCF is stable at this step (REFERENCE.md
anchors use 3 substeps of 4.4 ms). Fewer substeps per policy step is the main lever on speed.

Paddle motion per substep: one kinematics call per substep, at the substep's end pose; the
paddle's velocity over the substep is the finite difference of its start and end poses, so the
ball sees the blade move exactly from one MJX pose to the next (no second Jacobian call).

Observation (seed 000 E): the 8 latest 75 Hz frames of [ball position (3), 8 joint positions],
oldest first, shape (8, 11), each channel read from a physics-rate delay line at its own delay.
Action: 8 joint velocities (m/s, rad/s), passed through ttjax.robot.safety_layer, then through
the ABB/Festo action delays to the robot.
"""

from __future__ import annotations

import copy
import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import rewards
from envs.base import Env, State
from ttjax import ball, constants, latency, robot, samplers
from ttjax.config import bounded, choice, nested
from ttjax.errors import InputError
from ttjax.robot import inertia as robot_inertia
from ttjax.robot import servo
from ttjax.rotation import vee_over_dt

N_FRAMES = 8          # seed 000 E: 8 timesteps
N_CHANNELS = 11       # ball xyz + 8 joints
MISS_Y_M = -2.3       # an incoming ball past this y (behind the robot base) can no longer be hit
OUT_Y_M = 4.0         # a returned ball this far beyond the far end is gone


@dataclasses.dataclass(frozen=True)
class RallySpeed:
    """How the env's step is compiled (the `speed:` section of its config): speed only, the same
    numbers to float round-off. A resumed run may change it."""

    unroll_impacts: bool = dataclasses.field(default=False, metadata={
        "doc": "unroll the ball step's loop over its contacts (ttjax.ball.BallModel.unroll_impacts): "
               "false, one compiled pass body (compile time flat); true, the passes can fuse on a GPU"})
    chain_products: str = choice("auto", *robot.CHAIN_PRODUCTS,
                                 doc="the robot chain's 3 x 3 products (KinematicChain.products, the safety "
                                     "layer's and kinematics: chain's): auto = broadcast multiply-adds off the "
                                     "CPU and `@` on the CPU; broadcast or matmul on any backend")


@dataclasses.dataclass(frozen=True)
class RallyConfig:
    """Everything that defines a rally env (YAML-loadable through ttjax.config)."""

    robot_mode: str = choice("servo", "servo", "dynamics",
                             doc="servo: servo_step (paddle pose per `kinematics`); dynamics: mjx.step")
    substeps: int = bounded(3, lo=1, hi=16, doc="physics steps per 75 Hz policy step")
    policy_hz: float = bounded(75.0, lo=1.0, hi=1000.0, doc="seed 000 D.2: 75 Hz")
    episode_steps: int = bounded(200, lo=1, hi=100000, doc="seed 000 Table 3: 200 steps")
    ball_distribution: str = dataclasses.field(default="s2r_oracle", metadata={
        "doc": "a name of ttjax/data/ball_tables.yaml (Table 1 player/M, mixtures, Table 9), "
               "'file:<player model>' or 'recorded:<ball-state JSON or folder>'"})
    reward_weights: str = choice("sim", "sim", "real", doc="seed 000 Table 5 column")
    latency: bool = dataclasses.field(default=True, metadata={"doc": "seed 000 Table 4 delays on"})
    obs_noise_ball_m: float = bounded(0.0, lo=0.0, hi=1.0, doc="std of noise on the observed ball")
    obs_noise_joint: float = bounded(0.0, lo=0.0, hi=1.0, doc="std of noise on observed joints (rad, m)")
    ball_model: str = dataclasses.field(default="isr", metadata={
        "doc": "'isr', 'gao' or the path of a ball-model JSON (ttjax sysid output)"})
    throw_candidates: int = bounded(16, lo=1, hi=256, doc="K candidates per throw")
    throw_spin: str = dataclasses.field(default="none", metadata={
        "doc": "spin of the table throws: 'none' (no spin, the behaviour trained configs had), 'player' (the "
               "spin ball_tables.yaml's `spin:` gives the distribution) or a name of ttjax/data/spin_tables.yaml "
               "(drawn from DeepMind's recorded states, not from the player); recorded throws keep their own"})
    servo_model: str = dataclasses.field(default="", metadata={
        "doc": "servo mode's surrogate: '' (ttjax/data/servo_params.json, no actuator delay) or the path of a "
               "servo_model.json (ttjax sysid-robot output: per-joint delays drawn per episode, limits, "
               "second-order term; format 2, from --coupled: the coupled model through the MJCF's M(q))"})
    kinematics: str = choice("mjx", "mjx", "chain",
                             doc="paddle pose by mjx.kinematics, or by ttjax.robot's plain-array chain "
                                 "extracted from the same MJCF (same numbers; far cheaper on CPU)")
    speed: RallySpeed = nested(RallySpeed)


@struct.dataclass
class RallyData:
    """The simulated world of one env."""

    q: jax.Array              # (8,) joint positions (m, rad)
    qd: jax.Array             # (8,) joint velocities
    mjx_data: Any             # mjx.Data in dynamics mode, else None
    ball: ball.BallState
    paddle_pos: jax.Array     # (3,) blade centre at the end of the last substep
    paddle_rot: jax.Array     # (3, 3)
    obs_line: jax.Array       # (L, 11) physics-rate history of [ball xyz, q], newest first
    cmd_line: jax.Array       # (La, 8) policy-rate history of safe commands, newest first
    cmd_prev: jax.Array       # (8,) last safe command
    cmd_prev2: jax.Array      # (8,) the one before
    qdd: jax.Array | None = None  # (8,) velocity rate, the servo's second-order / coupled state (None: first order)
    servo_cmd: jax.Array | None = None  # (8,) the coupled servo's slewed command (None: not the coupled model)


def _throw_spin(spin: str, spec: str):
    """The SpinDistribution (or None) of RallyConfig.throw_spin for the throw distribution `spec`."""
    if spin == "player":
        if spec.startswith("file:"):   # a player-model file with measured spin (ttjax isr2's identification)
            measured = samplers.player_model_spin(spec.split(":", 1)[1])
            if measured is not None:
                return measured
        spin = samplers.player_spin(spec if ":" not in spec else "")   # a player-model file: the default
    if spin not in samplers.spin_names():
        raise InputError(f"must be 'player' or one of {samplers.spin_names()}, got {spin!r}", field="throw_spin")
    return samplers.spin_distribution(spin)


def _sampler(spec: str, model, params, n_candidates: int, spin=None):
    if spec.startswith("recorded:"):
        rec = samplers.load_recorded(spec.split(":", 1)[1])
        return lambda key: samplers.sample_recorded(key, rec)
    boxes = samplers.distribution_from_file(spec.split(":", 1)[1]) if spec.startswith("file:") \
        else samplers.distribution(spec)
    return _box_sampler(boxes, model, params, n_candidates, spin)


def _box_sampler(boxes, model, params, n_candidates: int, spin=None):
    return lambda key: samplers.sample_throw(key, boxes, model, params, n_candidates, spin=spin)


# A bounce and a flight that do not repeat (ball.SCATTER_KEYS), each latent with the State.info key of the
# episode's draw.
_INFO_KEY = {ball.TABLE_NORMAL_TILT: "bounce_tilt_rad", ball.TABLE_RESTITUTION_KICK: "bounce_restitution_kick",
             ball.TABLE_SPIN_KICK: "bounce_spin_kick_radps", ball.DRAG_KD_OFFSET: "drag_kd_offset_per_m"}
_SCATTER_DRAWS = tuple((latent, spread, size, _INFO_KEY[latent]) for latent, spread, size in ball.SCATTER_KEYS)


class RallyEnv(Env):
    """reset(key) -> State; step(state, action) -> State; pure, jit- and vmap-able."""

    def __init__(self, config: RallyConfig = RallyConfig()):
        if config.robot_mode not in ("servo", "dynamics"):
            raise InputError(f"must be servo or dynamics, got {config.robot_mode!r}", field="robot_mode")
        self.config = config
        self._sim_dt = 1.0 / (config.policy_hz * config.substeps)
        self.ball_model, self.ball_params = ball.model_from_spec(config.ball_model)
        self.ball_model = self.ball_model.replace(unroll_impacts=config.speed.unroll_impacts)
        limits = robot.default_limits()
        self.limits = limits.replace(chain=limits.chain.replace(products=config.speed.chain_products))
        self.servo_params = robot.load_servo_params(config.servo_model or None)
        # A fitted servo model's actuator delays (drawn per episode) ride on the command line after the
        # Table 4 action latency; its second-order term steps with servo_step_2nd (a qdd state); the coupled
        # model (format 2) with coupled_servo_step through the MJCF's M(q) (qdd and slewed-command states).
        servo_on = config.robot_mode == "servo"
        self.servo_delay = servo_on and self.servo_params.has_delay
        self.servo_second = servo_on and self.servo_params.second_order
        self.servo_coupled = servo_on and self.servo_params.coupled
        self.servo_inertia = robot_inertia.default_chain_inertia() if self.servo_coupled else None
        self.servo_transition = (servo.second_order_transition(
            self.servo_params.tau_s, jnp.where(self.servo_params.wn_radps > 0, self.servo_params.wn_radps, 1.0),
            self._sim_dt) if self.servo_second else None)
        mj = robot.load_mjmodel()
        mj.opt.timestep = self._sim_dt
        self.mjx_model = robot.load_mjx(mj)
        self.q_home = jnp.asarray(robot.home_q(), jnp.float32)
        self.q_mid = 0.5 * (self.limits.q_min + self.limits.q_max)
        self.q_half = 0.5 * (self.limits.q_max - self.limits.q_min)
        pr, pt = ball.paddle_dimensions()
        self.paddle_radius_m = jnp.asarray(pr, jnp.float32)
        self.paddle_half_thickness_m = jnp.asarray(pt, jnp.float32)
        self.reward_spec = rewards.load_spec(config.reward_weights)
        self.latency_params = latency.load_table()
        max_delay = latency.max_delay_s(self.latency_params)
        self.obs_rows = latency.line_length(max_delay, self._sim_dt)
        self.cmd_rows = latency.line_length(max_delay + (servo.max_delay_s(self.servo_params) if self.servo_delay
                                                         else 0.0), self._sim_dt, hold=config.substeps)
        self.throw_spin = _throw_spin(config.throw_spin, config.ball_distribution)
        self.sample_throw = _sampler(config.ball_distribution, self.ball_model, self.ball_params,
                                     config.throw_candidates, self.throw_spin)
        # A fitted model whose bounces do not repeat (sysid's bounce_scatter, bounce_spin_scatter) carries
        # the spreads of the table's contact-normal tilt, restitution change and spin change, one whose flights'
        # drag does not (drag_scatter) the drag offset's (and a model file may give their means too): each
        # episode draws its own from them (none: every bounce and flight the same).
        # (latent key, info key, mean, spread) per drawn latent:
        self.scatter_draws = []
        for latent, spread_key, size, info_key in _SCATTER_DRAWS:
            spread = self.ball_params.extra.get(spread_key)
            if spread is not None:
                mean = jnp.asarray(self.ball_params.extra.get(latent, jnp.zeros(size)), jnp.float32).reshape(size)
                self.scatter_draws.append((latent, info_key, mean, jnp.asarray(spread, jnp.float32).reshape(size)))
        # Every episode starts at home: its paddle pose (and MJX data) are computed once, here.
        self.home_paddle = jax.tree_util.tree_map(np.asarray, jax.jit(self._paddle_pose)(self.q_home))
        self.home_mjx_data = (jax.jit(robot.make_dynamics_data)(self.mjx_model, self.q_home)
                              if config.robot_mode == "dynamics" else None)

    def with_throw_boxes(self, boxes) -> "RallyEnv":
        """This env with its table throws drawn from `boxes` (a samplers.distribution pytree; its arrays
        may be traced: a sweep's players batched as an env parameter, ttjax/trainers/_rally/players.py),
        everything else shared."""
        env = copy.copy(self)
        env.sample_throw = _box_sampler(boxes, self.ball_model, self.ball_params, self.config.throw_candidates,
                                        self.throw_spin)
        return env

    # -------------------------------------------------------------- sizes
    @staticmethod
    def spaces() -> tuple[tuple[int, int], int]:
        """(observation shape (frames, channels), action size): the task's, whatever the config, so a
        checkpoint's policy is rebuilt without building an env (ttjax.trainers.rally.load_policy)."""
        return (N_FRAMES, N_CHANNELS), robot.N_JOINTS

    @property
    def observation_size(self) -> tuple[int, int]:
        return self.spaces()[0]

    @property
    def action_size(self) -> int:
        return self.spaces()[1]

    @property
    def sim_dt(self) -> float:
        return self._sim_dt

    @property
    def n_substeps(self) -> int:
        return self.config.substeps

    @property
    def action_scale(self) -> jax.Array:
        """Joint speed limits (8,): a tanh policy times this is a full-range command."""
        return self.limits.qd_max

    # -------------------------------------------------------------- pieces
    def _paddle_pose(self, q):
        if self.config.kinematics == "chain":
            return robot.chain_paddle_pose(self.limits.chain, q)
        return robot.paddle_pose(self.mjx_model, q)

    def _frame(self, data: RallyData, info, key):
        """One observation frame (11,): each channel read at its own delay, plus noise."""
        f = latency.read(data.obs_line, info["obs_delay_steps"])
        cfg = self.config
        if cfg.obs_noise_ball_m > 0 or cfg.obs_noise_joint > 0:
            std = jnp.concatenate([jnp.full(3, cfg.obs_noise_ball_m), jnp.full(8, cfg.obs_noise_joint)])
            f = f + std * jax.random.normal(key, f.shape, jnp.float32)
        return f

    def _metrics_zero(self) -> dict:
        names = ["reward", "sparse_reward", "physics_fault", "hit", "land_opponent", "net_hit",
                 "floor_hit", "missed", "own_side_after_hit", "throw_valid", "throw_rejected",
                 "safety_scale", "episode_done", "timeout"]
        m = {n: jnp.zeros((), jnp.float32) for n in names}
        m.update({f"r_{t}": jnp.zeros((), jnp.float32) for t in rewards.TERMS})
        return m

    # -------------------------------------------------------------- reset
    def reset(self, key: jax.Array) -> State:
        """A fresh episode: a new throw (solved now), new latencies, the robot at home."""
        k_throw, k_rest = jax.random.split(key)
        return self.reset_with_throw(k_rest, self.sample_throw(k_throw))

    def reset_with_throw(self, key: jax.Array, throw: samplers.Throw) -> State:
        """`reset` with the throw given (auto-reset draws throws in bulk, once each)."""
        k_lat, k_obs, k_next = jax.random.split(key, 3)
        delays = latency.sample_delays_s(k_lat, self.latency_params, self.config.latency)
        q = self.q_home
        qd = jnp.zeros_like(q)
        mjx_data = self.home_mjx_data
        pos, rot = (jnp.asarray(a) for a in self.home_paddle)
        b = ball.BallState(pos=throw.pos_m, vel=throw.vel_mps, spin=throw.spin_radps)
        zeros8 = jnp.zeros(8, jnp.float32)
        data = RallyData(q=q, qd=qd, mjx_data=mjx_data, ball=b, paddle_pos=pos, paddle_rot=rot,
                         obs_line=latency.init_line(self.obs_rows, jnp.concatenate([b.pos, q])),
                         cmd_line=latency.init_line(self.cmd_rows, zeros8),
                         cmd_prev=zeros8, cmd_prev2=zeros8,
                         qdd=zeros8 if self.servo_second or self.servo_coupled else None,
                         servo_cmd=zeros8 if self.servo_coupled else None)
        info = {
            "delays_s": delays,
            "obs_delay_steps": latency.observation_delays(delays) / self._sim_dt,
            "act_delay_steps": latency.action_delays(delays) / self._sim_dt,
            "throw": throw,
            "accum": rewards.RewardAccum.zeros(),
            "own_bounces": jnp.zeros((), jnp.int32),
            "step": jnp.zeros((), jnp.int32),
            "physics_fault": jnp.zeros((), bool),
            "just_reset": jnp.zeros((), bool),
            "key": k_next,
        }
        if self.servo_delay:
            info["servo_delay_s"] = servo.draw_delays_s(jax.random.fold_in(k_next, 1000), self.servo_params)
            info["act_delay_steps"] = (latency.action_delays(delays) + info["servo_delay_s"]) / self._sim_dt
        for k, (_, info_key, mean, spread) in enumerate(self.scatter_draws):
            draw = mean + spread * jax.random.normal(jax.random.fold_in(k_next, 1 + k), mean.shape, jnp.float32)
            info[info_key] = draw if len(mean) > 1 else draw[0]
        frame = self._frame(data, info, k_obs)
        obs = jnp.broadcast_to(frame, (N_FRAMES, N_CHANNELS))
        metrics = self._metrics_zero()
        metrics["throw_valid"] = throw.valid.astype(jnp.float32)
        metrics["throw_rejected"] = throw.rejected.astype(jnp.float32)
        z = jnp.zeros((), jnp.float32)
        return State(data=data, obs=obs, reward=z, done=z, metrics=metrics, info=info)

    # -------------------------------------------------------------- step
    def _substeps(self, data: RallyData, info, cmd_line):
        """The physics substeps of one policy step; returns new data and aggregated events."""
        dt = self._sim_dt
        S = self.config.substeps
        dynamics = self.config.robot_mode == "dynamics"
        ball_params = self.ball_params
        own = {latent: info[info_key] for latent, _, _, info_key in _SCATTER_DRAWS if info_key in info}
        # The coupled model's M(q)^-1 at the policy step's start pose, held over its substeps (13.3 ms at 75 Hz: the
        # pose moves little; computing it per substep cost 3x its share of the step on a CPU).
        minv = (robot_inertia.spd_inverse(robot_inertia.mass_matrix(self.limits.chain, self.servo_inertia, data.q))
                if self.servo_coupled else None)
        if own:
            ball_params = ball_params.replace(extra={**ball_params.extra, **own})

        def body(carry, j):
            q, qd, qdd, uc, mjd, b, ppos, prot, obs_line, ev = carry
            cmd = latency.read(cmd_line, info["act_delay_steps"], since_push=j, hold=S)
            if dynamics:
                mjd = robot.dynamics_step(self.mjx_model, mjd, cmd, 1)
                q2, qd2 = mjd.qpos, mjd.qvel
                bad = robot.physics_diverged(mjd)
            elif self.servo_coupled:
                q2, qd2, qdd, uc = servo.coupled_servo_step(self.servo_params, self.limits, self.servo_inertia, q, qd,
                                                            qdd, uc, cmd, dt, minv=minv)
                bad = jnp.zeros((), bool)
            elif self.servo_second:
                q2, qd2, qdd = servo.servo_step_2nd(self.servo_params, self.limits, q, qd, qdd, cmd, dt,
                                                    self.servo_transition)
                bad = jnp.zeros((), bool)
            else:
                q2, qd2 = robot.servo_step(self.servo_params, self.limits, q, qd, cmd, dt)
                bad = jnp.zeros((), bool)
            ppos2, prot2 = self._paddle_pose(q2)
            paddle = ball.Paddle(pos=ppos, rot=prot, vel=(ppos2 - ppos) / dt,
                                 ang_vel=vee_over_dt(prot, prot2, dt),
                                 radius_m=self.paddle_radius_m, half_thickness_m=self.paddle_half_thickness_m)
            b2, e = ball.step(self.ball_model, ball_params, b, dt, paddle)
            obs_line = latency.push(obs_line, jnp.concatenate([b2.pos, q2]))
            first_bounce = e.table_bounce & ~ev["bounce"]
            ev = {
                "hit": ev["hit"] | e.paddle_hit,
                "cross_out": ev["cross_out"] | (e.net_cross & (b2.vel[1] > 0)),
                "cross_h": jnp.where(e.net_cross & (b2.vel[1] > 0), e.net_cross_height_m, ev["cross_h"]),
                "bounce": ev["bounce"] | e.table_bounce,
                "bounce_pos": jnp.where(first_bounce, e.table_bounce_pos, ev["bounce_pos"]),
                "n_bounces": ev["n_bounces"] + e.table_bounce.astype(jnp.int32),
                "net_hit": ev["net_hit"] | e.net_hit,
                "floor_hit": ev["floor_hit"] | e.floor_hit,
                "bad": ev["bad"] | bad | e.nonfinite,
                "min_dist": jnp.minimum(ev["min_dist"], jnp.linalg.norm(b2.pos - ppos2)),
            }
            return (q2, qd2, qdd, uc, mjd, b2, ppos2, prot2, obs_line, ev), None

        f = jnp.zeros((), bool)
        ev0 = {"hit": f, "cross_out": f, "cross_h": jnp.zeros((), jnp.float32), "bounce": f,
               "bounce_pos": jnp.zeros(3, jnp.float32), "n_bounces": jnp.zeros((), jnp.int32),
               "net_hit": f, "floor_hit": f, "bad": f, "min_dist": jnp.full((), jnp.inf, jnp.float32)}
        carry = (data.q, data.qd, data.qdd, data.servo_cmd, data.mjx_data, data.ball, data.paddle_pos, data.paddle_rot,
                 data.obs_line, ev0)
        # Servo substeps are unrolled on an accelerator: they fuse into one kernel sequence (no device
        # loop). On the CPU a loop runs as fast and compiles faster (rally evaluate + BGS update,
        # 2-core VM: 35 -> 26 s and 43 -> 32 s of XLA compile, the same numbers); mjx.step is big
        # enough that a loop costs little anywhere and unrolling triples its compile.
        unroll = (not dynamics) and jax.default_backend() != "cpu"
        (q, qd, qdd, uc, mjd, b, ppos, prot, obs_line, ev), _ = jax.lax.scan(body, carry, jnp.arange(S),
                                                                             unroll=unroll)
        return data.replace(q=q, qd=qd, qdd=qdd, servo_cmd=uc, mjx_data=mjd, ball=b, paddle_pos=ppos, paddle_rot=prot,
                            obs_line=obs_line), ev

    def step(self, state: State, action: jax.Array) -> State:
        """One policy step; a finished episode (done) is absorbing: it stays as it was, pays nothing."""
        nxt = self.step_unfrozen(state, action)
        frozen = state.replace(reward=jnp.zeros_like(state.reward),
                               metrics=jax.tree_util.tree_map(jnp.zeros_like, state.metrics)
                               | {"episode_done": jnp.ones((), jnp.float32)})
        return jax.tree_util.tree_map(lambda a, b_: jnp.where(state.done > 0, b_, a), nxt, frozen)

    def step_unfrozen(self, state: State, action: jax.Array) -> State:
        """`step` without the absorbing freeze: a finished episode steps on. For callers that mask
        finished episodes themselves (es rollouts): the freeze selects every field of the state at
        every step, a pass over memory that 90,000 batched episodes feel."""
        data, info = state.data, state.info
        dt_policy = self.dt
        action = jnp.where(jnp.isfinite(action), action, 0.0).astype(jnp.float32)
        cmd, scale = robot.safety_layer_with_scale(self.limits, data.q, data.cmd_prev, action, dt_policy)
        cmd_line = latency.push(data.cmd_line, cmd)
        new, ev = self._substeps(data, info, cmd_line)
        new = new.replace(cmd_line=cmd_line, cmd_prev=cmd, cmd_prev2=data.cmd_prev)

        fault = ev["bad"] | ~physics_finite(new)
        noisy = self.config.obs_noise_ball_m > 0 or self.config.obs_noise_joint > 0
        return finish_step(self, state, data, new, ev, cmd, scale, fault, self.config.episode_steps, noisy)


def physics_finite(new) -> jax.Array:
    """True when the joints, the ball and the paddle of a world (RallyData or the cell's) are finite."""
    b = new.ball
    return (jnp.all(jnp.isfinite(new.q)) & jnp.all(jnp.isfinite(new.qd)) & jnp.all(jnp.isfinite(b.pos))
            & jnp.all(jnp.isfinite(b.vel)) & jnp.all(jnp.isfinite(new.paddle_pos)))


def finish_step(env, state: State, data, new, ev: dict, cmd, scale, fault, episode_steps: int, noisy: bool,
                extra_metrics: dict | None = None, extra_info: dict | None = None) -> State:
    """The rules of a rally turn after one policy step's physics, shared by RallyEnv and the robot
    cell's env: the step's events `ev` (hit, bounces, net, floor, closest approach) become the
    reward facts, the ball's fate (missed, landed, dead, timeout), the rewards (envs.rewards), the next
    observation frame and the metrics. A faulted step pays nothing and keeps the previous world.
    `env` gives reward_spec, limits, q_mid/q_half/q_home, dt and _frame."""
    info = state.info
    dt_policy = env.dt
    acc = info["accum"]
    phase_before = acc.phase
    b = new.ball
    own_bounce = ev["bounce"] & (ev["bounce_pos"][1] < 0)
    own_bounces = info["own_bounces"] + jnp.where(ev["bounce_pos"][1] < 0, ev["n_bounces"], 0)
    incoming = phase_before == rewards.INCOMING
    missed = incoming & ~ev["hit"] & ((own_bounces >= 2) | (b.pos[1] < MISS_Y_M))
    own_after_hit = (phase_before >= rewards.HIT) & own_bounce
    over_table = (jnp.abs(new.paddle_pos[0]) <= constants.TABLE_HALF_WIDTH_M) & \
        (jnp.abs(new.paddle_pos[1]) <= constants.TABLE_HALF_LENGTH_M)
    lowest = robot.paddle_lowest_z(env.limits, new.paddle_pos, new.paddle_rot)
    facts = rewards.StepFacts(
        paddle_hit=ev["hit"], net_cross_out=ev["cross_out"], net_cross_height_m=ev["cross_h"],
        bounce_opponent=ev["bounce"] & (ev["bounce_pos"][1] > 0), bounce_pos_m=ev["bounce_pos"],
        ball_past_robot=missed, paddle_into_table=lowest < 0.0, paddle_over_table=over_table,
        paddle_height_m=new.paddle_pos[2], paddle_ball_dist_m=ev["min_dist"], fault=fault, q=new.q, qd_cmd=cmd,
        qd_cmd_prev=data.cmd_prev, qd_cmd_prev2=data.cmd_prev2)

    t = info["step"] + 1
    timeout = t >= episode_steps
    # Ball dead: landed (phase 3 after this step), net, floor, own side after the hit, missed,
    # gone long; or the throw could not be solved; or the physics faulted.
    landed_pre = ev["bounce"] & (ev["bounce_pos"][1] > 0) & (phase_before >= rewards.HIT)
    gone = b.pos[1] > constants.TABLE_HALF_LENGTH_M + OUT_Y_M
    dead = (landed_pre | ev["net_hit"] | ev["floor_hit"] | own_after_hit | missed | gone
            | ~info["throw"].valid)
    done = dead | timeout | fault
    reward, terms, sparse, acc_new = rewards.step_rewards(
        env.reward_spec, acc, facts, done, env.q_mid, env.q_half, env.q_home,
        env.limits.qd_max, env.limits.qdd_max, dt_policy)
    # A non-finite step never reaches a learner: zero reward, sanitized state, flagged.
    reward = jnp.where(fault, 0.0, reward)
    terms = jnp.where(fault, 0.0, terms)
    new = jax.tree_util.tree_map(lambda a, o: jnp.where(fault, o, a), new, data)

    key, k_obs = jax.random.split(info["key"]) if noisy else (info["key"], info["key"])
    frame = env._frame(new, info, k_obs)
    obs = jnp.concatenate([state.obs[1:], frame[None]], axis=0)
    obs = jnp.where(jnp.isfinite(obs), obs, 0.0)

    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    metrics = {"reward": reward, "sparse_reward": sparse, "physics_fault": f32(fault),
               "hit": f32(ev["hit"] & incoming), "land_opponent": f32(acc_new.phase == rewards.LANDED)
               * f32(phase_before != rewards.LANDED), "net_hit": f32(ev["net_hit"]),
               "floor_hit": f32(ev["floor_hit"]), "missed": f32(missed),
               "own_side_after_hit": f32(own_after_hit), "throw_valid": f32(info["throw"].valid),
               "throw_rejected": f32(info["throw"].rejected), "safety_scale": f32(scale),
               "episode_done": f32(done), "timeout": f32(timeout & ~dead)}
    metrics.update({f"r_{n}": terms[i] for i, n in enumerate(rewards.TERMS)})
    metrics.update(extra_metrics or {})
    info = dict(info, accum=acc_new, own_bounces=own_bounces, step=t,
                physics_fault=info["physics_fault"] | fault, key=key, **(extra_info or {}))
    return State(data=new, obs=obs, reward=reward, done=f32(done), metrics=metrics, info=info)
