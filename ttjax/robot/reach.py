"""Workspace check: where do the throws of a ball table cross the robot's end line after
their bounce, and what fraction of those points can the paddle centre reach (by `ik`)?

Used by tests/robot/test_reach.py (asserts a floor) and `python -m ttjax.robot.reach --json`.
"""

from __future__ import annotations

import argparse
import json

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from ttjax import constants
from ttjax.robot.ik import ik_multistart
from ttjax.robot.model import home_q

END_LINE_Y_M = -constants.TABLE_HALF_LENGTH_M


@struct.dataclass
class Crossings:
    pos_m: jnp.ndarray     # (N, 3) ball centre where it crosses y = END_LINE_Y_M after its bounce
    vel_mps: jnp.ndarray   # (N, 3)
    valid: jnp.ndarray     # (N,) crossed after a table bounce, before any floor/net hit


def end_line_crossings(key, n_throws: int, distribution: str = "s2r_oracle", dt_s: float = 1 / 300,
                       duration_s: float = 1.6) -> Crossings:
    """Sample n_throws from the named ball table (ttjax.samplers) under the i-S2R ball model
    and find where each crosses the robot's end line after bouncing on the table."""
    from ttjax import ball, samplers

    model, params = ball.isr_model()
    boxes = samplers.distribution(distribution)
    throws = jax.vmap(lambda k: samplers.sample_throw(k, boxes, model, params))(jax.random.split(key, n_throws))
    state0 = ball.BallState(pos=throws.pos_m, vel=throws.vel_mps, spin=throws.spin_radps)
    n_steps = int(round(duration_s / dt_s))
    states, events = jax.vmap(lambda s: ball.rollout(model, params, s, n_steps, dt_s))(state0)
    y = states.pos[..., 1]                                     # (N, n_steps + 1)
    bounced = jnp.cumsum(events.table_bounce, axis=1) > 0      # after step i (N, n_steps)
    spoiled = jnp.cumsum(events.floor_hit | events.net_hit, axis=1) > 0
    cross = bounced & ~spoiled & (y[:, :-1] >= END_LINE_Y_M) & (y[:, 1:] < END_LINE_Y_M)
    first = jnp.argmax(cross, axis=1)
    found = jnp.any(cross, axis=1)
    take = lambda a, i: jnp.take_along_axis(a, i[:, None, None], axis=1)[:, 0]  # noqa: E731
    p0, p1 = take(states.pos, first), take(states.pos, first + 1)
    v0 = take(states.vel, first)
    w = (p0[:, 1] - END_LINE_Y_M) / jnp.maximum(p0[:, 1] - p1[:, 1], 1e-9)
    pos = p0 + w[:, None] * (p1 - p0)
    return Crossings(pos_m=pos, vel_mps=v0, valid=found & throws.valid)


def ik_starts(limits, target, n_random: int, key):
    """Starts for `ik_multistart`: home with the gantry under the target (forehand), its
    mirror (backhand), and random arm poses with the gantry under the target."""
    home = home_q()
    gx = jnp.clip(target[0] - 0.3, limits.q_min[0], limits.q_max[0])
    fore = home.at[0].set(gx)
    back = home.at[0].set(jnp.clip(target[0] + 0.3, limits.q_min[0], limits.q_max[0])).at[2].set(-home[2])
    rand = jax.random.uniform(key, (n_random, 8), minval=0.6 * limits.q_min, maxval=0.6 * limits.q_max)
    rand = rand.at[:, 0].set(jnp.clip(target[0], limits.q_min[0], limits.q_max[0]))
    return jnp.concatenate([fore[None], back[None], rand], axis=0)


def reach(limits, targets, key, target_normal=None, n_random: int = 6, pos_tol_m: float = 0.01):
    """IK to each target (N, 3): returns the IKResult batch (success per target)."""
    keys = jax.random.split(key, targets.shape[0])

    def one(t, k):
        return ik_multistart(limits, t, target_normal, ik_starts(limits, t, n_random, k), pos_tol_m=pos_tol_m,
                             normal_tol_rad=0.35)
    return jax.vmap(one)(targets, keys)


def summary(n_throws: int = 256, seed: int = 0) -> dict:
    from ttjax.robot.limits import default_limits

    limits = default_limits()
    k_throw, k_ik = jax.random.split(jax.random.PRNGKey(seed))
    cr = jax.jit(end_line_crossings, static_argnums=(1,))(k_throw, n_throws)
    valid = np.asarray(cr.valid)
    targets = cr.pos_m[valid]
    pos_only = jax.jit(lambda t, k: reach(limits, t, k))(targets, k_ik)
    facing = jax.jit(lambda t, k: reach(limits, t, k, jnp.asarray([0.0, 1.0, 0.0])))(targets, k_ik)
    p = np.asarray(targets)
    return {
        "distribution": "s2r_oracle (seed 000 Table 9)", "throws": n_throws, "crossing": int(valid.sum()),
        "crossing_x_m": [float(p[:, 0].min()), float(p[:, 0].max())],
        "crossing_z_m": [float(p[:, 2].min()), float(p[:, 2].max())],
        "reach_fraction_position": float(np.mean(np.asarray(pos_only.success))),
        "reach_fraction_facing_opponent": float(np.mean(np.asarray(facing.success))),
        "criterion": "paddle centre within 1 cm of the crossing point; facing: also face normal within 20 deg of +y",
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--throws", type=int, default=256)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    result = summary(args.throws, args.seed)
    print(json.dumps(result, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
