"""Physical incoming balls for the stroke task: balls played from the opponent's side, flown with
ttjax.ball (drag, Magnus, Coulomb table bounce), read where they cross the hitting plane.

Why: seed 001's 11,000 balls were real serves; Table 2 gives only the RANGES of their hitting
states. Drawing each coordinate uniformly and independently fills corners of that box no real
ball reaches (a topspin ball rising fast at the table's height, ...), many of them unreturnable.
Here a launch (position behind the opponent's end line, velocity, spin: `incoming_launch` in
ttjax/data/stroke_tables.yaml) is drawn, flown, and kept only if it bounced once on the robot's
half, cleared the net, bounced early enough that the camera window before the plane is free
flight, and crossed the plane inside the Table 2 column's ranges (rejection, vectorized).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import ball
from ttjax import constants as C
from ttjax.ball.integrators import fly


def _uniform(key, ranges_lo_hi):
    lo, hi = jnp.asarray(ranges_lo_hi, jnp.float32).T
    return lo + (hi - lo) * jax.random.uniform(key, lo.shape)


def make_candidates(env, launch: dict, n_steps: int, dt_s: float):
    """`candidate(key) -> (seed-frame hitting state (9,), accepted)` for one launched ball."""
    from envs import stroke as S

    plane_y = env.plane_y
    ranges = env.ranges[:9]
    window_s = (env.config.observed_frames + 1) / env.config.camera_rate_hz
    pos_r = [launch[k] for k in ("pos_x_m", "pos_y_m", "pos_z_m")]
    bounce_r = [launch[k] for k in ("bounce_x_m", "bounce_y_m")]
    g = env.ball_params.gravity_mps2
    spin_r = [launch[k] for k in ("spin_x_radps", "spin_y_radps", "spin_z_radps")]
    model = env.ball_model.replace(max_impacts_per_step=2)

    def candidate(key):
        kp, kv, kt, ks = jax.random.split(key, 4)
        p0 = _uniform(kp, pos_r)
        # Aimed like a player: a bounce point on the robot's half and a flight time, and the
        # drag-free launch velocity that reaches it (drag and Magnus then move the real bounce).
        # Uniform launch velocities waste most balls off the table or out of Table 2.
        bounce = jnp.concatenate([_uniform(kv, bounce_r), jnp.zeros(1)])
        t_fly = _uniform(kt, [launch["flight_time_s"]])[0]
        v0 = (bounce - p0) / t_fly + jnp.asarray([0.0, 0.0, 0.5], jnp.float32) * g * t_fly
        w0 = _uniform(ks, spin_r)
        start = ball.BallState(pos=S.seed_to_world_pos(p0), vel=S.seed_to_world_vec(v0),
                               spin=S.seed_to_world_vec(w0))
        states, ev = ball.rollout(model, env.ball_params, start, n_steps, dt_s)
        y = states.pos[:, 1]
        crossed = y[1:] < plane_y                       # after step i the ball is past the plane
        any_cross = jnp.any(crossed)
        i = jnp.argmax(crossed)                         # the step in which it crosses
        idx = jnp.arange(n_steps)
        before = idx < i                                # steps wholly before the crossing step
        n_bounce = jnp.sum(ev.table_bounce & (idx <= i))
        bounce_i = jnp.argmax(ev.table_bounce)
        bounce_y = ev.table_bounce_pos[bounce_i, 1]
        bounce_t = bounce_i * dt_s + ev.table_bounce_time_s[bounce_i]
        bad = jnp.any((ev.net_hit | ev.floor_hit | ev.unresolved_contact | ev.nonfinite) & (idx <= i))
        s = jax.tree.map(lambda a: a[i], states)        # last state before the plane
        tau = (plane_y - s.pos[1]) / jnp.minimum(s.vel[1], -1e-3)
        at_plane = fly(model, env.ball_params, s, tau)
        t_plane = i * dt_s + tau
        hit_seed = jnp.concatenate([S.world_to_seed_pos(at_plane.pos), S.world_to_seed_vec(at_plane.vel),
                                    S.world_to_seed_vec(at_plane.spin)]).at[0].set(ranges[0, 0])
        in_box = jnp.all((hit_seed >= ranges[:, 0]) & (hit_seed <= ranges[:, 1]))
        ok = (any_cross & (n_bounce == 1) & jnp.any(ev.table_bounce & before) & (bounce_y < 0)
              & (bounce_y > -C.TABLE_HALF_LENGTH_M) & ~bad & (t_plane - bounce_t >= window_s)
              & in_box & jnp.all(jnp.isfinite(hit_seed)))
        return hit_seed, ok

    return candidate


def draw_pool(env, launch: dict, size: int, key, *, batch: int | None = None, n_steps: int = 120,
              dt_s: float = 0.01, max_batches: int = 200):
    """`size` accepted hitting states (seed frame, (size, 9)) and the acceptance rate.

    A host loop over jitted, vmapped batches of candidates (construction time only)."""
    batch = batch or int(min(4096, max(1024, 8 * size)))
    cand = jax.jit(jax.vmap(make_candidates(env, launch, n_steps, dt_s)))
    kept, tried = [], 0
    for b in range(max_batches):
        hs, ok = cand(jax.random.split(jax.random.fold_in(key, b), batch))
        hs, ok = np.asarray(hs), np.asarray(ok)
        kept.append(hs[ok])
        tried += batch
        if sum(len(k) for k in kept) >= size:
            break
    pool = np.concatenate(kept)
    accepted = len(pool)
    if accepted < size:
        raise RuntimeError(f"only {accepted} of {tried} launched balls met the Table 2 ranges; "
                           "widen incoming_launch in ttjax/data/stroke_tables.yaml")
    return jnp.asarray(pool[:size]), accepted / tried


def launch_ranges(tables: dict) -> dict:
    return tables["incoming_launch"]

