"""A scripted (not learned) rally controller: it shows the task is playable before any learning.

At the start of an episode it predicts the throw with ttjax.ball, picks where the ball will cross
a hitting plane after its bounce, solves IK (ttjax.robot.ik) for a paddle there whose face points
along the wanted return (a drag-free arc to the opponent half), servos the joints toward that
pose with a proportional joint-velocity command and swings the gantry forward through it at the
predicted time; once the ball is past, it returns home.

It is privileged: it plans from the throw's launch state (`state.info['throw']`), not from the
delayed observation, and it sees the env's true joint positions. Pure JAX, vmappable.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from ttjax import ball, batching, robot

HIT_PLANE_Y_M = -1.45        # 8 cm behind the robot's end line: after the bounce, near the home paddle
RETURN_TARGET_M = (0.0, 0.6)   # where the return should land (opponent half, x, y)
RETURN_SPEED_Y_MPS = 4.0       # forward speed of the arc the face is aimed along (a higher arc than the
#                                ball gets: the paddle returns it slower than aimed)
BRAKE_SHARE = 0.6           # of qdd_max used by the braking-curve approach (margin for the servo lag)
GAIN_PER_S = 15.0            # 1/s, joint-space P gain at the end of the approach (latency-predicted error)
PREDICT_STEPS = 400          # 1.8 s at 225 Hz: longer than any Table 9 throw's flight to the plane
SWING_S = 0.18              # the gantry's forward swing accelerates this long before the hit...
GANTRY_Y = 1                 # ...on the gantry's y axis (along the table, toward the opponent)


@struct.dataclass
class Plan:
    q_hit: jax.Array         # (8,) joint target at the hit
    hit_pos_m: jax.Array     # (3,) predicted ball position at the hitting plane
    t_hit_s: jax.Array       # predicted time of the hit since the throw
    reachable: jax.Array     # bool: IK found the pose


def plan(env, throw) -> Plan:
    """Where and how to meet one throw (see the module docstring)."""
    s0 = ball.BallState(pos=throw.pos_m, vel=throw.vel_mps, spin=throw.spin_radps)
    states, events = ball.rollout(env.ball_model, env.ball_params, s0, PREDICT_STEPS, env.sim_dt)
    bounced = jnp.cumsum(events.table_bounce.astype(jnp.int32)) > 0
    past = bounced & (states.pos[1:, 1] <= HIT_PLANE_Y_M)
    i = jnp.argmax(past)
    pos, vel = states.pos[1:][i], states.vel[1:][i]
    # The blade's grip (paddle friction) kills most of the ball's sliding, so the return leaves
    # roughly along the face normal: point the normal along the wanted return velocity, a
    # drag-free arc from the hit point to RETURN_TARGET_M at RETURN_SPEED_Y_MPS.
    target = jnp.asarray(RETURN_TARGET_M, jnp.float32)
    t_f = (target[1] - pos[1]) / RETURN_SPEED_Y_MPS
    g = env.ball_params.gravity_mps2
    v_out = jnp.stack([(target[0] - pos[0]) / t_f, RETURN_SPEED_Y_MPS,
                       (env.ball_params.radius_m - pos[2] + 0.5 * g * t_f ** 2) / t_f])
    normal = v_out / jnp.linalg.norm(v_out)
    # Start IK with the gantry forward, so the hit pose leaves room behind it for the swing.
    back = 0.5 * env.limits.qdd_max[GANTRY_Y] * SWING_S ** 2
    q0 = env.q_home.at[GANTRY_Y].set(env.limits.q_min[GANTRY_Y] + back + 0.02)
    res = robot.ik(env.limits, pos, normal, q0)
    return Plan(q_hit=res.q, hit_pos_m=pos, t_hit_s=(i + 1) * env.sim_dt, reachable=res.success & past.any())


def action(env, state, p: Plan) -> jax.Array:
    """Joint-velocity command (8,): the hit pose, a forward gantry swing through it, then home.

    The swing accelerates the gantry's y axis at its limit for SWING_S and passes the hit pose
    at the predicted time, shifted by the mean ABB action latency (Table 4: the controller
    knows the mean, not the episode's draw).
    """
    a = env.limits.qdd_max[GANTRY_Y]
    lead = env.latency_params.mean_s[3] if env.config.latency else 0.0
    tau = state.info["step"].astype(jnp.float32) * env.dt + lead - p.t_hit_s
    back = 0.5 * a * SWING_S ** 2
    y_swing = jnp.where(tau < -SWING_S, p.q_hit[GANTRY_Y] - back,
                        jnp.where(tau < 0, p.q_hit[GANTRY_Y] - back + 0.5 * a * (tau + SWING_S) ** 2,
                                  p.q_hit[GANTRY_Y] + a * SWING_S * tau))
    ff = jnp.where((tau >= -SWING_S) & (tau < 0), a * (tau + SWING_S), jnp.where(tau >= 0, a * SWING_S, 0.0))
    target = p.q_hit.at[GANTRY_Y].set(jnp.clip(y_swing, env.limits.q_min[GANTRY_Y], env.limits.q_max[GANTRY_Y]))
    feed = jnp.zeros(8).at[GANTRY_Y].set(ff)
    done_with_ball = state.info["accum"].out_of_play | (tau > 0.1)
    target = jnp.where(done_with_ball, env.q_home, target)
    feed = jnp.where(done_with_ball, 0.0, feed)
    # Error predicted one action latency ahead (the joints keep their speed meanwhile), then a
    # braking-curve speed law: full speed far away, sqrt(2 a |e|) when closing in, P gain at the end.
    err = target - (state.data.q + state.data.qd * lead)
    speed = jnp.minimum(jnp.minimum(env.limits.qd_max, jnp.sqrt(2 * BRAKE_SHARE * env.limits.qdd_max * jnp.abs(err))),
                        GAIN_PER_S * jnp.abs(err))
    return jnp.clip(feed + jnp.sign(err) * speed, -env.limits.qd_max, env.limits.qd_max)


def evaluate(env, key, n_episodes: int) -> dict:
    """Share of throws the controller hits and returns (lands on the opponent half)."""
    keys = jax.random.split(key, n_episodes)

    def episode(k):
        s = env.reset(k)
        p = plan(env, s.info["throw"])

        def body(carry, _):
            s, alive, hit, land, fault, ends, v_out = carry
            s = env.step(s, action(env, s, p))
            m = s.metrics
            new_hit = alive & (m["hit"] > 0)
            hit = hit | new_hit
            v_out = jnp.where(new_hit, s.data.ball.vel, v_out)
            land = land | (alive & (m["land_opponent"] > 0))
            fault = fault | (alive & (m["physics_fault"] > 0))
            ends = ends + alive * jnp.stack([m["net_hit"], m["floor_hit"], m["own_side_after_hit"], m["missed"],
                                             m["timeout"]])
            return (s, alive & (s.done == 0), hit, land, fault, ends, v_out), None

        f = jnp.zeros((), bool)
        init = (s, jnp.ones((), bool), f, f, f, jnp.zeros(5), jnp.zeros(3))
        (s, _, hit, land, fault, ends, v_out), _ = jax.lax.scan(body, batching.batched_like(k, init), None,
                                                                length=env.config.episode_steps)
        return hit, land, fault, p.reachable, s.info["throw"].valid, ends, v_out

    hit, land, fault, reach, valid, ends, v_out = jax.jit(jax.vmap(episode))(keys)
    n = float(valid.sum())
    return {"episodes": n_episodes, "valid_throws": n,
            "hit_share": float((hit & valid).sum()) / max(n, 1.0),
            "return_share": float((land & valid).sum()) / max(n, 1.0),
            "ik_reachable_share": float((reach & valid).sum()) / max(n, 1.0),
            "physics_faults": int(fault.sum()),
            "episode_ends": dict(zip(["net_hit", "floor_hit", "own_side_after_hit", "missed", "timeout"],
                                     [float(x) for x in ends.sum(0)])),
            "mean_ball_velocity_after_hit_mps": [float(x) for x in (v_out * hit[:, None]).sum(0) / max(float(hit.sum()), 1.0)]}
