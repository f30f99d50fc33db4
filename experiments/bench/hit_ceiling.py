"""Hit ceiling: what share of a player's throws can the 8-DOF robot get its paddle to in time at all,
starting from home at reset, under its joint ranges, speeds, accelerations and the action latency?

    python experiments/bench/hit_ceiling.py --turns 1024 --out experiments/results/hit_ceiling

This is an UPPER BOUND on the hit rate, not a controller: it ignores the paddle orientation that a
return needs (any face orientation is allowed; the 5 redundant DOF are assumed to be able to set it),
the safety layer's braking near joint limits and its table rule (beyond a floor on the paddle
centre's height over the table), self-collision, and it is privileged: it knows the whole throw at
reset (as the scripted controller does; the policy only sees the ball through a 40 ms observation
delay). Everything is jit/vmap'd; there is no Python loop over throws.

Throws. Exactly the ones experiments/bench/miss_map.py evaluates: the run's rally env
(`rally.make_env`, same config and player), keys drawn as miss_map.py draws them (PRNGKey(seed),
one split per batch of --batch), `env.reset(key)` (so the same throw and the same per-episode Table 4
latency draw as the episode the controllers play). Each ball is flown with the env's ball model at
the env's physics step (ttjax.ball.rollout, 4.44 ms) without a paddle.

Candidates. The hitting window of a throw is the post-bounce flight: after its first bounce on the
robot half, before a second table bounce, a floor or net hit, y < envs.rally.MISS_Y_M (the env's
"missed") or the episode's horizon. Of the window's physics-step samples, those whose ball centre
lies within the paddle's workspace envelope (max shoulder-to-paddle distance over 200k random arm
poses, around any shoulder position the gantry allows, plus the blade tolerance) are kept, and up to
--candidates of them, evenly spread by rank, are tested.

Test of one candidate (ball centre b at time t since reset). Joint j may move from home by at most
D_j(t - d_j), d_j its episode's action delay (Festo 64.5 ms for the gantry, ABB 71 ms for the arm,
seed 000 Table 4, drawn per episode), so IK (ttjax.robot.ik, damped least squares, joint box clipped
every iteration) is solved inside the box home +- D_j intersected with the joint range, from several
starts (home; gantry moved toward the target; the arm turned toward it; random poses in the box):
any solution it finds is time-feasible by construction. The candidate counts if the paddle centre
ends within TOL of b. TOL = blade radius of the env's contact model (ttjax.robot.blade_disc, 0.0770 m) minus --margin
(default 0.02 m): the ball centre must pass >= 2 cm inside the blade's rim, with the face turned to
contain it (the ball touches the face when its centre is within the radius of the blade's axis). A
stricter 1.5 cm ("centre hit") figure is reported too. Over the table the IK target's height is
floored at table_clearance + half thickness (a flat blade just above the safety clearance).
A throw is reachable if any of its candidates counts.

Motion bounds D_j(tau) (tau = time since the joint's first command can act):
  trapezoid (the headline): accelerate at qdd_max up to qd_max, arrive at any speed (moving through
      the ball is what a hit wants): D = a tau^2 / 2 (tau <= v/a), else v tau - v^2 / (2a).
  env_pipeline: the env's own pipeline from rest, simulated per joint: commands ramped at the safety
      layer's rule 4 (a dt per 75 Hz step) to qd_max, held per policy step, through the servo
      (first-order, tau ~ 33 ms, with its qdd_max clip); tighter than the trapezoid by the servo lag.
  kinematic: no time limit (joint ranges only): tells space from time.
  informed: the trapezoid, but the motion may only start once the ball's velocity is observable:
      the episode's ball observation delay plus 2 policy frames (26.7 ms) after reset, added to d_j
      (a rough bound for a policy that reacts to the ball; the privileged bounds above know it at 0).

Also reported: the ceiling if the ball must be met before it passes a plane y = Y (end line, home
paddle, arm base, ...), i.e. how far behind the robot the window's hits lie; and the 1.5 cm figures.

Then the controllers are re-run on the same keys (miss_map.py's turn runner: the run's policy and
ttjax.scripted) to split their hits and misses into reachable / unreachable throws. Sanity check:
nearly every throw a controller hits must be classed reachable.

Validation ("block", a lower bound that the env itself confirms): a third, privileged controller
plans at reset the earliest candidate whose paddle-centre pose (IK within 1 cm, face turned toward
the incoming ball as far as IK can) lies in a conservative box (stop there, 0.8 qdd_max, 40 ms
margin for the servo lag), servos the joints there with ttjax.scripted's braking-curve speed law
(0.6 qdd_max) and holds the paddle still in the ball's path. Its hit rate in the real env (same
turn runner, same throws) is a demonstrated lower bound on what the robot can hit (it does not aim
returns either).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from envs.rally import MISS_Y_M  # noqa: E402
from ttjax import ball, constants, latency, robot, rotation  # noqa: E402
from ttjax import eval as ev  # noqa: E402
from ttjax.cli.bench import device_name  # noqa: E402
from ttjax.runs import plt, save_figure, write_json  # noqa: E402
from miss_map import load, play, scripted_controller, turn_keys  # noqa: E402  (experiments/bench)

GRID = ev.GRID
INFORMED_FRAMES = 2        # policy frames needed, after the first delayed ball observation, to see the velocity
STRICT_TOL_M = 0.015       # "centre hit" tolerance reported beside the blade one
# Planes the ball must be met before (y, m): the end line, the home paddle, the arm base, its back edge,
# and envs.rally.MISS_Y_M (the whole window).
HIT_PLANES_Y_M = (-1.37, -1.45, -1.6, -1.75, -2.0, MISS_Y_M)
BLOCK_TOL_M = 0.01         # validation controller: IK position error it accepts
BLOCK_BRAKE_SHARE = 0.6    # ... its braking acceleration share of qdd_max (as ttjax.scripted)
BLOCK_PLAN_SHARE = 0.8     # ... the acceleration share its stop-there planning box assumes
BLOCK_MARGIN_S = 0.04      # ... and time margin for the servo lag (~33 ms)


# ------------------------------------------------------------------ workspace envelope
def _shoulder(chain, q):
    """World origin of the j2 frame (the arm's shoulder) for joint vector q (j1 turns about it)."""
    pos, rot = jnp.zeros(3), jnp.eye(3)
    for i in range(3):
        pos = pos + rot @ chain.joint_pos[i]
        rot = rot @ chain.joint_rot[i]
        if chain.joint_is_slide[i]:
            pos = pos + rot @ (chain.joint_axis[i] * q[i])
        else:
            rot = rot @ rotation.axis_angle(chain.joint_axis[i], q[i], mm=robot.model._mm)
    return pos + rot @ chain.joint_pos[3]


def envelope(limits, n: int = 200_000, seed: int = 123):
    """(shoulder at gantry 0 (3,), max shoulder-to-paddle-centre distance) over random arm poses."""
    q = jax.random.uniform(jax.random.PRNGKey(seed), (n, 8), minval=limits.q_min, maxval=limits.q_max)
    q = q.at[:, :2].set(0.0)
    p = jax.vmap(lambda x: robot.chain_paddle_pose(limits.chain, x)[0])(q)
    s = jax.vmap(lambda x: _shoulder(limits.chain, x))(q)
    return np.asarray(s[0]), float(jnp.max(jnp.linalg.norm(p - s, axis=1)))


# ------------------------------------------------------------------ motion bounds
def trapezoid_reach(tau, v, a):
    """Largest displacement from rest in tau (>= 0) under |qd| <= v, |qdd| <= a, any final speed."""
    tau = jnp.maximum(tau, 0.0)
    return jnp.where(tau <= v / a, 0.5 * a * tau ** 2, v * tau - v ** 2 / (2 * a))


def rest_reach(tau, v, a):
    """Largest displacement from rest to rest in tau (>= 0) under |qd| <= v, |qdd| <= a."""
    tau = jnp.maximum(tau, 0.0)
    return jnp.where(tau <= 2 * v / a, 0.25 * a * tau ** 2, v * tau - v ** 2 / a)


def pipeline_table(env, n_steps: int):
    """Displacement (n_steps + 1, 8) from rest at each physics step under the env's own pipeline with
    no latency: commands ramped by the safety layer's acceleration rule (a dt per policy step, from
    0) to qd_max, held per policy step, through ttjax.robot.servo_step at the physics step."""
    lim, S, dt = env.limits, env.n_substeps, env.sim_dt
    k = jnp.arange(n_steps) // S
    cmd = jnp.minimum((k[:, None] + 1) * lim.qdd_max * env.dt, lim.qd_max)          # (n, 8)
    big = lim.replace(q_min=lim.q_min - 1e3, q_max=lim.q_max + 1e3)               # no range stop

    def body(c, u):
        q, qd = robot.servo_step(env.servo_params, big, c[0], c[1], u, dt)
        return (q, qd), q

    _, qs = jax.lax.scan(body, (jnp.zeros(8), jnp.zeros(8)), cmd)
    return jnp.concatenate([jnp.zeros((1, 8)), qs])


def pipeline_reach(table, dt, tau):
    """table (n + 1, 8) read at tau (8,) s, linearly interpolated, 0 before 0."""
    x = jnp.clip(tau / dt, 0.0, table.shape[0] - 1.001)
    i = jnp.floor(x).astype(jnp.int32)
    f = x - i
    j = jnp.arange(8)
    return jnp.where(tau > 0, (1 - f) * table[i, j] + f * table[i + 1, j], 0.0)


# ------------------------------------------------------------------ the analysis (jit'd)
def build(env, n_candidates: int, n_random: int, n_iters: int, tol: float, horizon_steps: int):
    lim = env.limits
    home = env.q_home
    dt = env.sim_dt
    n_steps = horizon_steps
    shoulder0, r_max = envelope(lim)
    g_lo = jnp.asarray([lim.q_min[0], lim.q_min[1]])
    g_hi = jnp.asarray([lim.q_max[0], lim.q_max[1]])
    sh0 = jnp.asarray(shoulder0)
    table = pipeline_table(env, n_steps)
    z_floor = float(lim.table_clearance_m + lim.paddle_half_thickness_m)
    home_pad = jnp.asarray(env.home_paddle[0])
    hx, hy = float(home_pad[0] - sh0[0]), float(home_pad[1] - sh0[1])
    az_home = float(np.arctan2(hy, hx))

    def candidates(throw):
        """Up to n_candidates (index, valid) of post-bounce in-envelope samples of one throw."""
        s0 = ball.BallState(pos=throw.pos_m, vel=throw.vel_mps, spin=throw.spin_radps)
        st, e = ball.rollout(env.ball_model, env.ball_params, s0, n_steps, dt)
        own = e.table_bounce & (e.table_bounce_pos[:, 1] < 0)
        n_bounce = jnp.cumsum(e.table_bounce.astype(jnp.int32))
        n_own = jnp.cumsum(own.astype(jnp.int32))
        spoiled = jnp.cumsum((e.floor_hit | e.net_hit).astype(jnp.int32)) > 0
        pos = st.pos[1:]                                         # state after step i, time (i + 1) dt
        past = jnp.cumsum((pos[:, 1] < MISS_Y_M).astype(jnp.int32)) > 0
        window = (n_own >= 1) & (n_bounce == n_own) & (n_own <= 1) & ~spoiled & ~past & throw.valid
        # Envelope: distance from the ball to the box of shoulder positions the gantry allows.
        lo = sh0 + jnp.asarray([g_lo[0], g_lo[1], 0.0])
        hi = sh0 + jnp.asarray([g_hi[0], g_hi[1], 0.0])
        gap = jnp.linalg.norm(pos - jnp.clip(pos, lo, hi), axis=1)
        ok = window & (gap <= r_max + tol)
        cnt = jnp.sum(ok)
        cum = jnp.cumsum(ok.astype(jnp.int32))
        k = jnp.arange(n_candidates)
        rank = jnp.where(cnt > n_candidates, (k * cnt) // n_candidates, k)
        idx = jnp.clip(jnp.searchsorted(cum, rank + 1, side="left"), 0, n_steps - 1)
        bounce_i = jnp.argmax(own)
        return {"pos": pos[idx], "vel": st.vel[1:][idx], "t": (idx + 1) * dt, "valid": k < cnt, "n_window": jnp.sum(window),
                "n_envelope": cnt, "bounce_xy": e.table_bounce_pos[bounce_i, :2],
                "bounce_t": (bounce_i + 1) * dt, "has_window": jnp.any(window)}

    def box(t, delays8, extra, mode):
        tau = t - delays8 - extra
        if mode == "kinematic":
            d = jnp.full(8, 1e3)
        elif mode == "env_pipeline":
            d = pipeline_reach(table, dt, tau)
        elif mode == "block":   # the validation controller's own (conservative) bound: stop there
            d = rest_reach(tau - BLOCK_MARGIN_S, lim.qd_max, BLOCK_PLAN_SHARE * lim.qdd_max)
        else:
            d = trapezoid_reach(tau, lim.qd_max, lim.qdd_max)
        return jnp.maximum(home - d, lim.q_min), jnp.minimum(home + d, lim.q_max)

    def starts(target, lo, hi, key):
        fore = home.at[0].set(jnp.clip(target[0] - hx, lo[0], hi[0]))
        # Turn j1 so the arm points at the target (about the shoulder at the gantry's nearest x).
        sx = jnp.clip(target[0] - sh0[0], lo[0], hi[0])
        az = jnp.arctan2(target[1] - sh0[1], target[0] - sh0[0] - sx)
        turn_a = home.at[0].set(sx).at[2].set(home[2] + (az - az_home))     # j1's sign convention
        turn_b = home.at[0].set(sx).at[2].set(home[2] - (az - az_home))     # either way round
        back = home.at[0].set(jnp.clip(target[0] + hx, lo[0], hi[0])).at[2].set(-home[2])
        u = jax.random.uniform(key, (n_random, 8))
        rand = lo + u * (hi - lo)
        s = jnp.concatenate([home[None], fore[None], turn_a[None], turn_b[None], back[None], rand], axis=0)
        return jnp.clip(s, lo, hi)

    def solve(b, lo, hi, key, normal=None):
        over = (jnp.abs(b[0]) <= constants.TABLE_HALF_WIDTH_M) & (jnp.abs(b[1]) <= constants.TABLE_HALF_LENGTH_M)
        target = b.at[2].set(jnp.where(over, jnp.maximum(b[2], z_floor), b[2]))
        lb = lim.replace(q_min=lo, q_max=hi)
        res = jax.vmap(lambda q0: robot.ik(lb, target, normal, q0, n_iters=n_iters))(starts(target, lo, hi, key))
        p = jax.vmap(lambda q: robot.chain_paddle_pose(lim.chain, q)[0])(res.q)
        err = jnp.linalg.norm(p - b, axis=1)
        i = jnp.argmin(err + (0.0 if normal is None else 0.01 * res.normal_err_rad))
        return err[i], res.q[i]

    # The validation controller ("block"): plan at reset, from the throw and this episode's latency
    # draw (privileged, as ttjax.scripted), the earliest candidate whose paddle-centre pose (face turned
    # toward the incoming ball where IK can) lies inside a conservative stop-there box, then servo the
    # joints there with a braking-curve speed law and hold the paddle still in the ball's path.
    lead = latency.action_delays(env.latency_params.mean_s) if env.config.latency else jnp.zeros(8)

    def block_plan(state):
        throw = state.info["throw"]
        c = candidates(throw)
        d8 = jnp.broadcast_to(latency.action_delays(state.info["delays_s"]), (n_candidates, 8))
        lo, hi = jax.vmap(functools.partial(box, mode="block"))(c["t"], d8, jnp.zeros(n_candidates))
        normal = -c["vel"] / jnp.linalg.norm(c["vel"], axis=1, keepdims=True)
        keys = jax.random.split(jax.random.PRNGKey(0), n_candidates)
        err, q = jax.vmap(solve)(c["pos"], lo, hi, keys, normal)
        ok = c["valid"] & (err <= BLOCK_TOL_M)
        i = jnp.argmax(ok)
        return {"q": q[i], "ok": jnp.any(ok), "t": c["t"][i]}

    def block_action(state, plan):
        e = plan["q"] - (state.data.q + state.data.qd * lead)
        speed = jnp.minimum(jnp.minimum(lim.qd_max, jnp.sqrt(2 * BLOCK_BRAKE_SHARE * lim.qdd_max * jnp.abs(e))),
                            15.0 * jnp.abs(e))
        return jnp.where(plan["ok"], jnp.sign(e) * speed, 0.0)

    cand_fn = jax.jit(jax.vmap(candidates))
    box_jits = {m: jax.jit(jax.vmap(functools.partial(box, mode=m))) for m in ("trapezoid", "env_pipeline", "kinematic")}
    box_fn = lambda t, d, x, mode: box_jits[mode](t, d, x)  # noqa: E731
    solve_fn = jax.jit(jax.vmap(solve))
    return cand_fn, box_fn, solve_fn, (block_plan, block_action), {"envelope_r_max_m": r_max, "shoulder_at_gantry0_m": shoulder0.tolist(),
                                       "table_z_floor_m": z_floor, "pipeline_table": np.asarray(table)}


def run_flat(fn, b, lo, hi, keys, chunk: int, only):
    """fn over the flat candidate rows where `only` is set, in fixed-size chunks (one compile);
    the other rows get err = inf."""
    n = b.shape[0]
    rows = np.flatnonzero(only)
    err = np.full(n, np.inf, np.float32)
    for s in range(0, len(rows), chunk):
        r = rows[s:s + chunk]
        m = len(r)
        r_pad = np.concatenate([r, np.full(chunk - m, r[0])])
        e, _ = fn(b[r_pad], lo[r_pad], hi[r_pad], keys[r_pad])
        err[r] = np.asarray(e)[:m]
    return err


# ------------------------------------------------------------------ reporting
def per_cell(cell, valid, x):
    out = np.full(GRID * GRID, np.nan)
    for c in range(GRID * GRID):
        m = valid & (cell == c)
        if m.any():
            out[c] = float(np.mean(x[m]))
    return out.reshape(GRID, GRID)


def split(hit, valid, reach):
    hit, miss = valid & hit, valid & ~hit
    return {"hits": int(hit.sum()), "misses": int(miss.sum()),
            "hits_reachable": int((hit & reach).sum()), "hits_unreachable": int((hit & ~reach).sum()),
            "misses_reachable": int((miss & reach).sum()), "misses_unreachable": int((miss & ~reach).sum()),
            "hit_share_classed_reachable": float((hit & reach).sum() / max(hit.sum(), 1)),
            "hit_rate_on_reachable": float((hit & reach).sum() / max((valid & reach).sum(), 1)),
            "miss_share_reachable": float((miss & reach).sum() / max(miss.sum(), 1))}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--run", default="experiments/results/h200_bgs_warm_24700",
                   help="rally run folder (env + policy); experiments/results/hit_ceiling was made with the "
                        "update-11400 policy, whose checkpoint is in git history (b6c724e)")
    p.add_argument("--player", default=None)
    p.add_argument("--turns", type=int, default=1024)
    p.add_argument("--batch", type=int, default=256)
    p.add_argument("--seed", type=int, default=1, help="miss_map.py's --seed (same throws)")
    p.add_argument("--candidates", type=int, default=32, help="hitting points tested per throw")
    p.add_argument("--random-starts", type=int, default=3, help="random IK starts (besides 5 fixed ones)")
    p.add_argument("--iters", type=int, default=40, help="IK iterations")
    p.add_argument("--margin", type=float, default=0.02, help="m inside the blade rim the ball centre must pass")
    p.add_argument("--chunk", type=int, default=2048)
    p.add_argument("--no-controllers", action="store_true", help="skip re-running the policy and scripted controller")
    p.add_argument("--no-block", action="store_true", help="skip the validation controller (block)")
    p.add_argument("--out", default=None, help="folder for hit_ceiling.json and hit_ceiling.png")
    a = p.parse_args(argv)
    t_start = time.perf_counter()
    cfg, theta, norm, env, player = load(a.run, a.player)
    horizon = cfg.learner.resolved().horizon
    n_steps = horizon * env.n_substeps
    tol = float(env.paddle_radius_m) - a.margin
    key_batches = turn_keys(a.seed, a.turns, a.batch)
    keys = jnp.concatenate(key_batches)

    # Throws and latency draws of the episodes (env.reset, as the turn runner does).
    st = jax.jit(jax.vmap(env.reset))(keys)
    throw, delays = st.info["throw"], st.info["delays_s"]
    act_d = jax.vmap(latency.action_delays)(delays)                                     # (T, 8)
    informed = delays[:, latency.BALL_OBS] + INFORMED_FRAMES * env.dt                   # (T,)

    cand_fn, box_fn, solve_fn, block_ctl, info = build(env, a.candidates, a.random_starts, a.iters, tol, n_steps)
    t0 = time.perf_counter()
    c = jax.device_get(cand_fn(throw))
    T, K = c["valid"].shape
    flat = lambda x: np.asarray(x).reshape(T * K, *np.shape(x)[2:])  # noqa: E731
    b, t, cv = flat(c["pos"]), flat(c["t"]).astype(np.float32), flat(c["valid"])
    d8 = np.repeat(np.asarray(act_d), K, axis=0)
    extra = {"trapezoid": np.zeros(T * K, np.float32), "env_pipeline": np.zeros(T * K, np.float32),
             "kinematic": np.zeros(T * K, np.float32), "informed": np.repeat(np.asarray(informed), K)}
    ik_keys = np.asarray(jax.random.split(jax.random.PRNGKey(a.seed + 7), T * K))
    timing = {"candidates_s": time.perf_counter() - t0}

    # The headline bound on every candidate; a smaller box (env_pipeline, informed) can only do worse,
    # so it is solved where the trapezoid succeeded; no time limit only better, so where it failed.
    errs = {}
    for name, only in (("trapezoid", lambda: cv), ("kinematic", lambda: cv & (errs["trapezoid"] > STRICT_TOL_M)),
                       ("env_pipeline", lambda: cv & (errs["trapezoid"] <= tol)),
                       ("informed", lambda: cv & (errs["trapezoid"] <= tol))):
        t0 = time.perf_counter()
        lo, hi = (np.asarray(x) for x in box_fn(jnp.asarray(t), jnp.asarray(d8), jnp.asarray(extra[name]),
                                                 "trapezoid" if name == "informed" else name))
        errs[name] = run_flat(solve_fn, b, lo, hi, ik_keys, a.chunk, only())
        if name == "kinematic":
            errs[name] = np.minimum(errs[name], errs["trapezoid"])
        timing[f"ik_{name}_s"] = time.perf_counter() - t0
        timing[f"ik_{name}_problems"] = int(only().sum())
    E = {k: np.where(cv, v, np.inf).reshape(T, K) for k, v in errs.items()}
    reach = {k: (v <= tol).any(1) for k, v in E.items()}
    reach_strict = {k: (v <= STRICT_TOL_M).any(1) for k, v in E.items()}
    valid = np.asarray(throw.valid)
    tK = t.reshape(T, K)
    yK = b[:, 1].reshape(T, K)
    first_ok = np.where((E["trapezoid"] <= tol), tK, np.inf).min(1)
    first_y = {}
    for k in ("trapezoid", "env_pipeline"):
        fi = np.argmax(E[k] <= tol, axis=1)
        first_y[k] = np.where((E[k] <= tol).any(1), yK[np.arange(T), fi], np.nan)
    best_err = {k: v.min(1) for k, v in E.items()}
    # Ceiling if the ball must be met before it passes the plane y = Y (y from the net toward the robot).
    planes = {k: {f"{Y:.2f}": ((E[k] <= tol) & (yK >= Y)).any(1) for Y in HIT_PLANES_Y_M}
              for k in ("trapezoid", "env_pipeline")}

    # Controllers on the same keys.
    ctl = {}
    if not a.no_controllers:
        for name, controller in (("policy", None), ("scripted", scripted_controller(env)), ("block", block_ctl)):
            if name == "block" and a.no_block:
                continue
            t0 = time.perf_counter()
            ctl[name] = play(env, cfg, theta, norm, key_batches, controller)
            timing[f"rerun_{name}_s"] = time.perf_counter() - t0
    # Cells: where the incoming ball bounced, as miss_map.py records it (first 75 Hz step below 7 cm on
    # the robot half) when the controllers ran, else the exact bounce of our rollout.
    exact_xy = np.asarray(c["bounce_xy"])
    in_xy = ctl["policy"].in_land_xy_m if "policy" in ctl else exact_xy
    in_xy = np.where(np.isfinite(in_xy).all(1, keepdims=True), in_xy, exact_xy)
    cell = ev._cell(in_xy, 0.0, constants.TABLE_HALF_LENGTH_M)
    cell_exact = ev._cell(exact_xy, 0.0, constants.TABLE_HALF_LENGTH_M)

    out = {
        "run": str(a.run), "player": player, "turns": int(T), "valid": int(valid.sum()), "seed": a.seed,
        "same_throws_as": "experiments/bench/miss_map.py --seed %d --batch %d --turns %d" % (a.seed, a.batch, a.turns),
        "upper_bound_caveats": "paddle orientation ignored (any face orientation assumed settable), privileged "
                               "(throw known at reset), safety-layer braking near joint limits and table rule "
                               "ignored beyond a height floor, no self-collision check",
        "criterion": {"tol_m": tol, "strict_tol_m": STRICT_TOL_M, "blade_radius_m": float(env.paddle_radius_m),
                      "margin_m": a.margin,
                      "rule": "some post-bounce ball position b(t) in the workspace envelope has an IK solution "
                              "with the paddle centre within tol of b, inside the box home +- D_j(t - d_j) of "
                              "each joint j (d_j: the episode's action delay)",
                      "candidates_per_throw": K, "ik_starts": 5 + a.random_starts, "ik_iters": a.iters},
        "reachable_fraction": {k: float(v[valid].mean()) for k, v in reach.items()},
        "reachable_fraction_strict_1.5cm": {k: float(v[valid].mean()) for k, v in reach_strict.items()},
        "headline": "trapezoid",
        "cells": {"rows": "from the net outward", "cols": "x from -w to +w",
                  "share_pct": [[float(100 * np.mean(valid & (cell == r * GRID + q))) for q in range(GRID)]
                                for r in range(GRID)],
                  **{f"reachable_{k}": per_cell(cell, valid, v).tolist() for k, v in reach.items()},
                  "reachable_trapezoid_strict_1.5cm": per_cell(cell, valid, reach_strict["trapezoid"]).tolist(),
                  "reachable_env_pipeline_before_end_line": per_cell(cell, valid, planes["env_pipeline"]["-1.37"]).tolist()},
        "reachable_fraction_if_met_before_plane_y": {
            "note": "the ball must be met (some feasible candidate) with its centre at y >= the plane; "
                    "-1.37 end line, -1.45 home paddle / scripted hitting plane, -1.75 arm base, -2.30 the env's "
                    "miss line (= the whole window, the headline)",
            **{k: {Y: float(r[valid].mean()) for Y, r in v.items()} for k, v in planes.items()}},
        "cell_agreement_with_exact_bounce": float(np.mean(cell == cell_exact)),
        "window": {"throws_without_window": int((~np.asarray(c["has_window"]) & valid).sum()),
                   "window_s_p5_p50_p95": (np.percentile(np.asarray(c["n_window"])[valid], [5, 50, 95]) * env.sim_dt).tolist(),
                   "in_envelope_s_p5_p50_p95": (np.percentile(np.asarray(c["n_envelope"])[valid], [5, 50, 95]) * env.sim_dt).tolist(),
                   "throws_with_more_in_envelope_samples_than_candidates": int((np.asarray(c["n_envelope"]) > K).sum())},
        "earliest_feasible_ball_y_m_p5_p50_p95": {k: np.nanpercentile(v[valid], [5, 50, 95]).tolist()
                                                  for k, v in first_y.items()},
        "earliest_feasible_hit_time_s_p5_p50_p95": np.percentile(first_ok[np.isfinite(first_ok)], [5, 50, 95]).tolist()
        if np.isfinite(first_ok).any() else None,
        "envelope": {k: v for k, v in info.items() if k != "pipeline_table"},
        "motion_bound_at_0.3s": {"trapezoid": np.asarray(trapezoid_reach(0.3, env.limits.qd_max, env.limits.qdd_max)).tolist(),
                                 "env_pipeline": np.asarray(info["pipeline_table"][int(round(0.3 / env.sim_dt))]).tolist(),
                                 "joints": list(robot.JOINT_NAMES)},
    }
    for name, o in ctl.items():
        hit = o.hit
        out[name] = {"hit_rate": float(hit[o.valid].mean()), "valid": int(o.valid.sum()),
                     **{k: split(hit, o.valid & valid, r) for k, r in reach.items()},
                     "trapezoid_strict_1.5cm": split(hit, o.valid & valid, reach_strict["trapezoid"]),
                     "by_plane_trapezoid": {Y: split(hit, o.valid & valid, r) for Y, r in planes["trapezoid"].items()},
                     "hit_rate_cells": per_cell(cell, o.valid, hit).tolist(),
                     "misses_reachable_cells": [[int((o.valid & ~hit & reach["trapezoid"] & (cell == r * GRID + q)).sum())
                                                 for q in range(GRID)] for r in range(GRID)],
                     "misses_unreachable_cells": [[int((o.valid & ~hit & ~reach["trapezoid"] & (cell == r * GRID + q)).sum())
                                                   for q in range(GRID)] for r in range(GRID)],
                     "hit_but_unreachable_best_err_m": np.round(best_err["trapezoid"][o.valid & hit & ~reach["trapezoid"]], 4).tolist()}
    if "policy" in ctl and "scripted" in ctl:
        ph, sh = ctl["policy"].hit, ctl["scripted"].hit
        out["either_controller_hits"] = float((ph | sh)[valid].mean())
    wall = time.perf_counter() - t_start
    out["timing_s"] = {**timing, "total_wall_s": wall}
    out["device"] = device_name()
    out["wall_s"] = wall
    print(json.dumps({k: out[k] for k in ("reachable_fraction", "reachable_fraction_strict_1.5cm", "window",
                                          "earliest_feasible_hit_time_s_p5_p50_p95", "timing_s")}, indent=1))
    for name in ctl:
        print(name, json.dumps({k: out[name][k] for k in ("hit_rate", "trapezoid", "kinematic", "env_pipeline")}, indent=1))
    for k in reach:
        print(f"reachable_{k}", np.round(np.asarray(out["cells"][f"reachable_{k}"]), 3).tolist())
    if a.out:
        d = Path(a.out)
        d.mkdir(parents=True, exist_ok=True)
        write_json(d / "hit_ceiling.json", out)
        np.savez_compressed(d / "per_throw.npz", valid=valid, cell=cell, bounce_xy=exact_xy, in_land_xy=in_xy,
                            **{f"reach_{k}": v for k, v in reach.items()},
                            **{f"best_err_{k}": v for k, v in best_err.items()},
                            earliest_feasible_t=first_ok, earliest_feasible_y_trapezoid=first_y["trapezoid"],
                            earliest_feasible_y_env_pipeline=first_y["env_pipeline"], start_xy=np.asarray(throw.pos_m[:, :2]),
                            **{f"hit_{k}": o.hit for k, o in ctl.items()})
        figure(out, ctl, valid, reach, exact_xy, first_y, d / "hit_ceiling.png")
        print(f"outputs in {d}/: hit_ceiling.json, hit_ceiling.png, per_throw.npz")
    return 0


def figure(out, ctl, valid, reach, bounce_xy, first_y, path):
    pyplot = plt()
    fig, axes = pyplot.subplots(2, 4, figsize=(17, 8.2))
    panels = [("reachable_trapezoid", "reachable (headline: trapezoid bound)"),
              ("reachable_env_pipeline_before_end_line", "env servo pipeline, ball met\nbefore the end line (y >= -1.37)"),
              ("reachable_informed", "trapezoid, motion starts after the\nball obs. delay + 2 frames")]
    for ax, (name, title) in zip(axes[0], panels):
        _grid(ax, np.asarray(out["cells"][name], float), title)
    ax = axes[0, 3]
    bins = np.linspace(-2.3, -0.9, 29)
    for k, col in (("trapezoid", "tab:blue"), ("env_pipeline", "tab:orange")):
        y = first_y[k][valid & np.isfinite(first_y[k])]
        ax.hist(y, bins=bins, histtype="step", color=col, label=k)
    ax.axvline(-constants.TABLE_HALF_LENGTH_M, color="k", ls="--", lw=0.8)
    ax.text(-constants.TABLE_HALF_LENGTH_M, ax.get_ylim()[1] * 0.95, " end line", fontsize=7)
    ax.axvline(-1.75, color="grey", ls=":", lw=0.8)
    ax.text(-1.75, ax.get_ylim()[1] * 0.85, " arm base", fontsize=7)
    ax.set_xlabel("ball y at the earliest feasible meeting point (m)")
    ax.set_ylabel("throws")
    ax.legend(fontsize=7)
    ax.set_title("how early the paddle can meet the ball", fontsize=9)
    r = np.asarray(out["cells"]["reachable_trapezoid"], float)
    for ax, name in zip(axes[1, :3], ("policy", "scripted", "block")):
        if name in ctl:
            _grid(ax, np.asarray(out[name]["hit_rate_cells"], float),
                  f"{name} hit rate {out[name]['hit_rate']:.1%}\n(ceiling in brackets)", extra=r)
        else:
            ax.axis("off")
    ax = axes[1, 3]
    m = valid
    rt = reach["trapezoid"]
    ax.scatter(bounce_xy[m & rt, 0], -bounce_xy[m & rt, 1], s=4, c="tab:green", label="reachable")
    ax.scatter(bounce_xy[m & ~rt, 0], -bounce_xy[m & ~rt, 1], s=10, c="tab:red", label="unreachable")
    if "policy" in ctl:
        h = ctl["policy"].hit
        ax.scatter(bounce_xy[m & rt & ~h, 0], -bounce_xy[m & rt & ~h, 1], s=16, facecolors="none",
                   edgecolors="k", linewidths=0.6, label="policy miss (reachable)")
    w, L = constants.TABLE_HALF_WIDTH_M, constants.TABLE_HALF_LENGTH_M
    ax.plot([-w, w, w, -w, -w], [0, 0, L, L, 0], "k-", lw=1)
    for k in (1, 2):
        ax.axvline(-w + 2 * w * k / GRID, color="grey", lw=0.5)
        ax.axhline(L * k / GRID, color="grey", lw=0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("distance from the net (m)")
    ax.set_title("incoming bounce on the robot half", fontsize=9)
    ax.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    rf = out["reachable_fraction"]
    fig.suptitle(f"Hit ceiling (upper bound: paddle orientation ignored), {out['player']}, {out['valid']} throws, "
                 f"tol {out['criterion']['tol_m'] * 100:.1f} cm: reachable {rf['trapezoid']:.1%} (trapezoid), "
                 f"{rf['env_pipeline']:.1%} (env pipeline), {rf['kinematic']:.1%} (space only), "
                 f"{rf['informed']:.1%} (informed start)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)


def _grid(ax, arr, title, extra=None):
    im = ax.imshow(arr, origin="lower", cmap="viridis", vmin=0, vmax=1)
    for (i, j), v in np.ndenumerate(arr):
        s = "-" if not np.isfinite(v) else f"{v:.2f}"
        if extra is not None and np.isfinite(extra[i, j]):
            s += f"\n({extra[i, j]:.2f})"
        ax.text(j, i, s, ha="center", va="center", color="w", fontsize=8)
    ax.set_title(title, fontsize=9)
    ax.set_xticks(range(GRID), ["-x", "centre", "+x"])
    ax.set_yticks(range(GRID), ["net", "mid", "end"])


if __name__ == "__main__":
    sys.exit(main())
