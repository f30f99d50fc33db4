"""`CellEnv`: the robot cell as an env with the rally env's reset/step/State contract (envs.base),
so ttjax.eval's turn runner, the ES rollouts and ttjax.isr2 run policies in it unchanged.

One policy step (75 Hz) is `substeps` robot steps of the cell file's `robot.dt_s` (default
10 x 1.333 ms, so the 4 ms joint log is every 3rd step). Per robot step, the command that reached
the controller (the policy's safe command through the Table 4 action latency with the cell's
offsets) drives the MJX robot (ttjax.cell.robot: its delay line, limits and hidden actuator
values). The ball cannot move the robot, so it is stepped afterwards over the whole policy step
(ttjax.cell.ball_backend `advance`), the paddle moving between the MJX site poses of each robot
step. Hits, bounces and net contacts are the ball's own events, so rewards (envs.rewards) and
outcomes are judged by the cell's physics. Robot divergence, a non-finite ball, a ball through the
paddle and a ball the gated stepper could not resolve are faults: the episode ends, pays the C.1
fault, and the metrics count each kind.

`factors` swaps single parts of the cell back to the training sim's for the transfer-gap study
(ttjax.cell.gap); a cell proper runs with all four set to "cell":
  robot:   "cell" (the MJX robot)            | "sim" (ttjax.robot.servo_step + the kinematic chain)
  ball:    "cell" (the cell file's ball, spin) | "sim" (the training ball model, its throws)
  latency: "cell" (Table 4 + the offsets)    | "sim" (Table 4)
  sensing: "cell" (observation noise)        | "sim" (none)
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs import rewards
from envs.base import Env, State
from envs.rally import N_CHANNELS, N_FRAMES, RallyEnv, finish_step, physics_finite
from ttjax import ball as tball
from ttjax import latency, robot, samplers
from ttjax.cell import ball_backend
from ttjax.cell import config as cellcfg
from ttjax.cell.robot import CellRobot
from ttjax.errors import InputError

FACTORS = ("robot", "ball", "latency", "sensing")
ALL_CELL = {f: "cell" for f in FACTORS}

METRIC_NAMES = ("reward", "sparse_reward", "physics_fault", "hit", "land_opponent", "net_hit", "floor_hit", "missed",
                "own_side_after_hit", "throw_valid", "throw_rejected", "safety_scale", "episode_done", "timeout",
                "robot_fault", "ball_fault", "pass_through", "ball_unresolved", "ball_windows",
                "ball_window_rounds", "ball_window_substeps")


@struct.dataclass
class CellData:
    """The cell's world of one env."""

    q: jax.Array              # (8,) joint positions (m, rad)
    qd: jax.Array             # (8,) joint velocities
    robot: Any                # CellRobotState (factor robot=cell), else None
    ball: tball.BallState     # the ball as seen from outside (pos, vel, spin)
    ball_sim: Any             # the ball backend's own state
    paddle_pos: jax.Array     # (3,) blade centre the ball last met
    paddle_rot: jax.Array     # (3, 3)
    obs_line: jax.Array       # (L, 11) robot-step history of [ball xyz, q], newest first
    cmd_line: jax.Array       # (La, 8) policy-rate history of safe commands, newest first
    cmd_prev: jax.Array
    cmd_prev2: jax.Array


def _spin_kwargs(spec: str, dist: str, file: str | None) -> dict:
    """sample_throw's spin option for the cell file's `throws.spin`."""
    if spec == "none":
        return {}
    if spec == "player":
        if dist.startswith("file:"):
            raise InputError("throws.spin: 'player' needs a named distribution; name a spin distribution "
                             "(ttjax/data/spin_tables.yaml) for a player-model file", file=file, field="throws.spin")
        spec = samplers.player_spin(dist)
    d = samplers.spin_distribution(spec)
    return {} if d is None else {"spin": d}


class CellEnv(Env):
    """reset(key) -> State; step(state, action) -> State; pure, jit- and vmap-able."""

    def __init__(self, cfg: cellcfg.CellConfig | None = None, *, file: str | None = None, factors: dict | None = None,
                 record: bool = False, train_ball_model: str = "isr", distribution: str | None = None,
                 runtime_safety: bool = False):
        cfg = cfg if cfg is not None else cellcfg.load()
        self.cell_config = cfg
        self.file = file
        self.factors = {**ALL_CELL, **(factors or {})}
        bad = [k for k, v in self.factors.items() if k not in FACTORS or v not in ("cell", "sim")]
        if bad:
            raise InputError(f"factors must map {FACTORS} to 'cell' or 'sim', got {bad[0]}={self.factors[bad[0]]!r}")
        self.record = record
        # The action is already the safe command (the robot runtime's numpy safety layer ran it: --export).
        self.runtime_safety = runtime_safety
        self.hidden = cellcfg.hidden_values(cfg)
        self._substeps_n = cfg.substeps
        self._sim_dt = cfg.robot.dt_s
        self.limits = robot.default_limits()
        self.q_home = jnp.asarray(robot.home_q(), jnp.float32)
        self.q_mid = 0.5 * (self.limits.q_min + self.limits.q_max)
        self.q_half = 0.5 * (self.limits.q_max - self.limits.q_min)
        self.reward_spec = rewards.load_spec(cfg.reward_weights)

        # Robot.
        if self.factors["robot"] == "cell":
            self.robot = CellRobot(self.hidden, self._sim_dt, self.limits, tick_steps=cfg.log_every_steps)
            self.home_paddle = (self.robot.home_paddle_pos, self.robot.home_paddle_rot)
        else:
            self.robot = None
            self.servo_params = robot.load_servo_params()
            self.home_paddle = tuple(np.asarray(a) for a in
                                     jax.jit(lambda q: robot.chain_paddle_pose(self.limits.chain, q))(self.q_home))

        # Ball, and the throws that go with it (the planner-visible model `ball_model`/`ball_params` is
        # the training side's: what a controller on the robot predicts with, not the cell's).
        self.ball_model, self.ball_params = ball_backend.analytic_model(train_ball_model)
        dist = distribution or cfg.throws.distribution
        recorded = dist.startswith("recorded:")
        if recorded:      # recorded ball states as they were (position, velocity, spin): no launch solve
            rec_throws = samplers.load_recorded(dist.split(":", 1)[1])
        else:
            boxes = samplers.distribution_from_file(dist.split(":", 1)[1]) if dist.startswith("file:") \
                else samplers.distribution(dist)
        if self.factors["ball"] == "cell":
            self.ball = ball_backend.make(cfg.ball, file)
            solve_model, solve_params = ball_backend.analytic_model(cfg.throws.solve_model)
            spin = {} if recorded else _spin_kwargs(cfg.throws.spin, dist, file)
        else:
            self.ball = ball_backend.AnalyticBall(train_ball_model)
            solve_model, solve_params = self.ball_model, self.ball_params
            spin = {}
        self.throw_spin = bool(spin) or recorded
        n_cand = cfg.throws.candidates
        if recorded:
            self.sample_throw = lambda key: samplers.sample_recorded(key, rec_throws)
        else:
            self.sample_throw = lambda key: samplers.sample_throw(key, boxes, solve_model, solve_params, n_cand, **spin)

        # Latency and sensing.
        table = latency.load_table()
        if self.factors["latency"] == "cell":
            table = table.replace(mean_s=table.mean_s + jnp.asarray(self.hidden["latency_offset_ms"] * 1e-3,
                                                                    jnp.float32))
        self.latency_params = table
        self.latency_on = cfg.sensing.latency
        sensing = self.factors["sensing"] == "cell"
        self.obs_noise_ball_m = cfg.sensing.obs_noise_ball_m if sensing else 0.0
        self.obs_noise_joint = cfg.sensing.obs_noise_joint if sensing else 0.0
        max_delay = latency.max_delay_s(table)
        self.obs_rows = latency.line_length(max_delay, self._sim_dt)
        self.cmd_rows = latency.line_length(max_delay, self._sim_dt, hold=self._substeps_n)
        # What ttjax.scripted reads of an env's config.
        self.config = _ScriptedView(latency=cfg.sensing.latency, episode_steps=cfg.episode_steps)

    # -------------------------------------------------------------- sizes
    @staticmethod
    def spaces() -> tuple[tuple[int, int], int]:
        """(observation shape, action size): the rally env's (a policy moves between the two)."""
        return RallyEnv.spaces()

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
        return self._substeps_n

    @property
    def action_scale(self) -> jax.Array:
        return self.limits.qd_max

    # -------------------------------------------------------------- pieces
    def _frame(self, data: CellData, info, key):
        f = latency.read(data.obs_line, info["obs_delay_steps"])
        if self.obs_noise_ball_m > 0 or self.obs_noise_joint > 0:
            std = jnp.concatenate([jnp.full(3, self.obs_noise_ball_m), jnp.full(8, self.obs_noise_joint)])
            f = f + std * jax.random.normal(key, f.shape, jnp.float32)
        return f

    def _metrics_zero(self) -> dict:
        m = {n: jnp.zeros((), jnp.float32) for n in METRIC_NAMES}
        m.update({f"r_{t}": jnp.zeros((), jnp.float32) for t in rewards.TERMS})
        return m

    def _record_zero(self):
        S = self._substeps_n
        return {"ball_pos": jnp.zeros((S, 3), jnp.float32), "q": jnp.zeros((S, 8), jnp.float32),
                "qd": jnp.zeros((S, 8), jnp.float32), "cmd": jnp.zeros((S, 8), jnp.float32)}

    # -------------------------------------------------------------- reset
    def reset(self, key: jax.Array) -> State:
        k_throw, k_rest = jax.random.split(key)
        return self.reset_with_throw(k_rest, self.sample_throw(k_throw))

    def reset_with_throw(self, key: jax.Array, throw: samplers.Throw) -> State:
        k_lat, k_obs, k_next = jax.random.split(key, 3)
        delays = latency.sample_delays_s(k_lat, self.latency_params, self.latency_on)
        q = self.q_home
        qd = jnp.zeros_like(q)
        pos, rot = (jnp.asarray(a) for a in self.home_paddle)
        bsim = self.ball.init(throw.pos_m, throw.vel_mps, throw.spin_radps, pos, rot)
        b = tball.BallState(*self.ball.ball(bsim))
        zeros8 = jnp.zeros(8, jnp.float32)
        data = CellData(q=q, qd=qd, robot=self.robot.init() if self.robot is not None else None, ball=b,
                        ball_sim=bsim, paddle_pos=pos, paddle_rot=rot,
                        obs_line=latency.init_line(self.obs_rows, jnp.concatenate([b.pos, q])),
                        cmd_line=latency.init_line(self.cmd_rows, zeros8), cmd_prev=zeros8, cmd_prev2=zeros8)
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
        if self.record:
            info["record"] = self._record_zero()
        frame = self._frame(data, info, k_obs)
        obs = jnp.broadcast_to(frame, (N_FRAMES, N_CHANNELS))
        metrics = self._metrics_zero()
        metrics["throw_valid"] = throw.valid.astype(jnp.float32)
        metrics["throw_rejected"] = throw.rejected.astype(jnp.float32)
        z = jnp.zeros((), jnp.float32)
        return State(data=data, obs=obs, reward=z, done=z, metrics=metrics, info=info)

    # -------------------------------------------------------------- step
    def _substeps(self, data: CellData, info, cmd_line, active):
        """The policy step's physics: the robot's S steps first (it does not feel the ball), then the
        ball over the whole step along the paddle's path (ball_backend `advance`), then the
        observation line. `active` False (a finished episode) leaves the ball as it was."""
        dt = self._sim_dt
        S = self._substeps_n
        cell_robot = self.robot is not None

        def body(carry, j):
            q, qd, rst, bad = carry
            cmd = latency.read(cmd_line, info["act_delay_steps"], since_push=j, hold=S)
            if cell_robot:
                rst, ppos2, prot2, bad_robot = self.robot.step(rst, cmd, info["step"] * S + j)
                q2, qd2 = rst.mjx_data.qpos, rst.mjx_data.qvel
                cmd = rst.cmd_held
            else:
                q2, qd2 = robot.servo_step(self.servo_params, self.limits, q, qd, cmd, dt)
                ppos2, prot2 = robot.chain_paddle_pose(self.limits.chain, q2)
                bad_robot = jnp.zeros((), bool)
            # Per robot step: the joints at its start and the command the controller applied over it
            # (the recorders), the joints and the paddle at its end.
            return (q2, qd2, rst, bad | bad_robot), {"q": q, "qd": qd, "cmd": cmd, "q_end": q2,
                                                      "ppos": ppos2, "prot": prot2}

        carry = (data.q, data.qd, data.robot, jnp.zeros((), bool))
        # A loop over the robot steps (not unrolled): mjx.step is big, one compiled body keeps compile time flat.
        (q, qd, rst, robot_bad), r = jax.lax.scan(body, carry, jnp.arange(S))
        path_pos = jnp.concatenate([data.paddle_pos[None], r["ppos"]])
        path_rot = jnp.concatenate([data.paddle_rot[None], r["prot"]])
        bsim, e, bpos = self.ball.advance(data.ball_sim, path_pos, path_rot, dt, active)
        rows = jnp.concatenate([bpos, r["q_end"]], axis=1)                     # (S, 11), oldest first
        obs_line = jnp.concatenate([rows[::-1], data.obs_line], axis=0)[:data.obs_line.shape[0]]
        ev = {
            "hit": e["paddle_hit"], "cross_out": e["cross_out"], "cross_h": e["net_cross_height_m"],
            "bounce": e["table_bounce"], "bounce_pos": e["table_bounce_pos"], "n_bounces": e["n_table_bounces"],
            "net_hit": e["net_hit"], "floor_hit": e["floor_hit"], "robot_bad": robot_bad,
            "ball_bad": e["nonfinite"] | e["unresolved"], "unresolved": e["unresolved"], "windows": e["windows"],
            "rounds": e["rounds"], "sequential_substeps": e["sequential_substeps"],
            "pass_through": e["pass_through"],
            "min_dist": jnp.min(jnp.linalg.norm(bpos - r["ppos"], axis=1)),
        }
        rec = None
        if self.record:
            # The cameras see no ball after a stop-surface contact ended its step (held there, not moving).
            seen = jnp.arange(S) < e["stopped_step"]
            rec = {"ball_pos": jnp.where(seen[:, None], bpos, jnp.nan), "q": r["q"], "qd": r["qd"], "cmd": r["cmd"]}
        b = tball.BallState(*self.ball.ball(bsim))
        return data.replace(q=q, qd=qd, robot=rst, ball=b, ball_sim=bsim, paddle_pos=r["ppos"][-1],
                            paddle_rot=r["prot"][-1], obs_line=obs_line), ev, rec

    def step(self, state: State, action: jax.Array) -> State:
        """One policy step; a finished episode (done) is absorbing: it stays as it was, pays nothing."""
        nxt = self.step_unfrozen(state, action)
        frozen = state.replace(reward=jnp.zeros_like(state.reward),
                               metrics=jax.tree_util.tree_map(jnp.zeros_like, state.metrics)
                               | {"episode_done": jnp.ones((), jnp.float32)})
        return jax.tree_util.tree_map(lambda a, b_: jnp.where(state.done > 0, b_, a), nxt, frozen)

    def step_unfrozen(self, state: State, action: jax.Array) -> State:
        data, info = state.data, state.info
        dt_policy = self.dt
        action = jnp.where(jnp.isfinite(action), action, 0.0).astype(jnp.float32)
        # The safety layer as the robot's software runs it: nominal limits, the measured joints.
        if self.runtime_safety:
            cmd, scale = action, jnp.ones((), jnp.float32)
        else:
            cmd, scale = robot.safety_layer_with_scale(self.limits, data.q, data.cmd_prev, action, dt_policy)
        cmd_line = latency.push(data.cmd_line, cmd)
        # A finished episode's next state is discarded (by `step`'s freeze, or the ES rollout's mask):
        # its ball need not move.
        new, ev, rec = self._substeps(data, info, cmd_line, state.done <= 0)
        new = new.replace(cmd_line=cmd_line, cmd_prev=cmd, cmd_prev2=data.cmd_prev)

        finite = physics_finite(new)
        fault = ev["robot_bad"] | ev["ball_bad"] | ev["pass_through"] | ~finite
        f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        extra = {"robot_fault": f32(ev["robot_bad"] | ~finite), "ball_fault": f32(ev["ball_bad"]),
                 "pass_through": f32(ev["pass_through"]), "ball_unresolved": f32(ev["unresolved"]),
                 "ball_windows": f32(ev["windows"]), "ball_window_rounds": f32(ev["rounds"]),
                 "ball_window_substeps": f32(ev["sequential_substeps"])}
        noisy = self.obs_noise_ball_m > 0 or self.obs_noise_joint > 0
        return finish_step(self, state, data, new, ev, cmd, scale, fault, self.cell_config.episode_steps, noisy,
                           extra_metrics=extra, extra_info={"record": rec} if self.record else None)


@dataclasses.dataclass(frozen=True)
class _ScriptedView:
    latency: bool
    episode_steps: int


def from_file(path=None, overrides=None, **kw) -> CellEnv:
    """A CellEnv of the cell file at `path` (default experiments/cells/default.yaml)."""
    cfg = cellcfg.load(path, overrides)
    return CellEnv(cfg, file=str(path) if path is not None else str(cellcfg.DEFAULT_CELL), **kw)
