"""A synthetic play set: rallies between two virtual players, simulated with the cell's MuJoCo ball
(ttjax.cell.ball_mjx.MjxBall: table, net and paddle contacts are MuJoCo's soft contacts, drag and
Magnus through xfrc_applied), seen by a 200 Hz camera in a lab frame (issue 37, item 5).

The data do not come from ttjax.ball (the model `ttjax sysid` fits, with its impulse bounce), so a
fit that reaches the floor here has learnt the MuJoCo ball, not itself.

A rally
- serve: the server (at y < 0 or y > 0, drawn per rally, so flights go both ways) tosses the ball
  0.25-0.4 m up from a hand 12-20 cm above the table level, 8-28 cm behind the end line, and hits it
  on its way down, 13-23 cm above the hand, so that it bounces on the server's half, then on the receiver's.
- strokes: once the ball has bounced on the receiver's half and rises, the receiver plans a stroke
  that meets it 0-60 ms after its apex; `strokes` racket hits per rally (the serve included), then
  the last ball flies on to the floor and the recording ends (or earlier, at a net or floor touch).
- a stroke is a blade (the MJX ball model's one paddle, moved from one end to the other between
  flights; it only touches the ball) swept at constant velocity V with its face normal n fixed,
  through the point where it meets the ball at the planned time. n, V are solved for a chosen exit
  velocity and spin with a rigid-impulse racket rule (restitution 0.81, the ball rolling on the face
  at exit; a thin-shell ball, so a tangential change dv_t turns the spin by -(3 / 2r) n x dv_t):
  the exit spin has a drawn magnitude of 100-300 rad/s and a random axis (top, back and side spin
  mixed: the face is tilted from the impulse direction by an angle whose direction is drawn
  uniformly), and the exit velocity lands on the far half (aimed with the same air model's RK4
  flight, the bounce of a serve with a Coulomb impulse rule, e 0.82, mu 0.25). The rules only aim:
  every recorded position is MjxBall's, and the truth spins are MuJoCo's after the hit.
- stepping: MjxBall.step at its dt_s (12.5 us, 400 substeps per 5 ms camera frame), jit + vmap
  over rallies, lax.scan over frames (fine stepping throughout: 12 rallies of 5 s take 152 s on
  2 cores, so ball_gated's contact-gated stepping is not needed here).

Camera (`record`): the true centre every 5 ms (200 Hz) plus 2 mm Gaussian noise per axis, 3 % of
frames dropped, 1 % false detections at their own times between frames, uniform in the view
(the table's surroundings, 3.2 x 5.4 x 1.4 m), written in a lab frame: the world turned about z
by a drawn yaw (20-40 deg) and moved by a drawn horizontal offset (1-3 m) and +0.76 m in z (floor
origin). One recording per rally (traj_id r00, r01, ...), from the toss to the ball's death.

Physics checks (`physics_checks`, written to truth.json). 12 rallies of up to 6 strokes, 5 s each,
seed 0 (`python -m ttjax.cell.play_synth OUT --rallies 12`), on the shared 2-core CPU VM,
2026-12-24: 67 racket hits (6, 6, 6, 6, 3, 6, 6, 5, 5, 6, 6, 6 per rally), 92.5 % of them cross the
net and land on the far half, 74 table bounces, 3 net touches, no aim without a valid candidate,
0 pass-throughs (MjxBall's count); the table bounces' normal restitution (vz out / in at the
contact: the frames either side of the bounce flown to the table plane by RK4 of the same air)
has median 0.857, p10-p90 0.831-0.894 (a check of four oblique bounces at 2.5-4.2 m/s normal gave
0.81-0.85 at both dt 12.5 us and 1.5625 us: below the 0.89-0.90 that ball_mjx's docstring states
for its bench), and the spins 10 ms after the hits are 70-282 rad/s, median 193 (aimed 100-300:
MuJoCo's racket grips a little less than the aiming rule's rolling exit, and the incoming spin
along the face normal passes through). Simulating took 152 s (compile included); 10,638 camera
rows, 104 of them false.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import constants as C
from ttjax.cell import ball_mjx as bm

R = C.BALL_RADIUS_M
G = C.GRAVITY_MPS2
HALF_L, HALF_W = C.TABLE_HALF_LENGTH_M, C.TABLE_HALF_WIDTH_M
PARK = (0.0, 0.0, -5.0)            # the blade between strokes: under the floor, out of reach


@dataclasses.dataclass(frozen=True)
class PlayConfig:
    """A play set's knobs (units in the names)."""

    n_rallies: int = 12
    strokes: int = 6                       # racket hits per rally, the serve included
    duration_s: float = 5.0                # simulated per rally (a rally cut short just ends early)
    frame_s: float = 0.005                 # 200 Hz camera frame = one MjxBall.step
    spin_radps: tuple[float, float] = (100.0, 300.0)
    toss_m: tuple[float, float] = (0.25, 0.4)
    noise_m: float = 0.002
    missing_fraction: float = 0.03
    false_fraction: float = 0.01
    yaw_deg: tuple[float, float] = (20.0, 40.0)
    offset_m: tuple[float, float] = (1.0, 3.0)
    lab_height_m: float = -C.FLOOR_Z_M     # lab z = world z + this (the lab's origin on the floor)
    racket_restitution: float = 0.81       # aiming only (MjxBall's paddle measures 0.805-0.809)
    table_restitution: float = 0.82        # aiming only (this set's MjxBall bounces measure 0.81-0.85)
    table_friction: float = 0.25           # aiming only


# ------------------------------------------------------------------ aiming (never the data)
_P = bm.MjxBallParams()
_EZ = jnp.asarray([0.0, 0.0, 1.0], jnp.float32)


def _acc(v, w):
    return -G * _EZ + bm.air_accel(_P, v, w)


def _rk4(p, v, w, h):
    k1p, k1v = v, _acc(v, w)
    k2p, k2v = v + 0.5 * h * k1v, _acc(v + 0.5 * h * k1v, w)
    k3p, k3v = v + 0.5 * h * k2v, _acc(v + 0.5 * h * k2v, w)
    k4p, k4v = v + h * k3v, _acc(v + h * k3v, w)
    return p + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p), v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)


def _fly(p, v, w, h, n: int):
    """Free flight (gravity, drag, Magnus with constant spin) of n RK4 steps of h s: the end state
    and the path (n + 1, 3), (n + 1, 3)."""
    def body(c, _):
        c = _rk4(*c, w, h)
        return c, c

    (pe, ve), (ps, vs) = jax.lax.scan(body, (p, v), None, length=n)
    return pe, ve, jnp.concatenate([p[None], ps]), jnp.concatenate([v[None], vs])


def _shoot(p0, target, t_s, w, iters: int = 5, n: int = 48):
    """Exit velocity that puts the ball (spin w) at `target` t_s later (fixed point on the miss)."""
    v = (target - p0) / t_s + 0.5 * G * t_s * _EZ
    for _ in range(iters):
        pe, _, _, _ = _fly(p0, v, w, t_s / n, n)
        v = v + (target - pe) / t_s
    return v


def _impulse(v_in, w_in, n, surf_v, e, mu):
    """Rigid-impulse contact of a thin-shell ball (I = 2/3 m r^2) with a surface of normal n moving at
    surf_v: normal restitution e, tangential Coulomb friction mu up to rolling at exit."""
    rel = v_in - surf_v
    vn = jnp.dot(rel, n)
    dvn = -(1.0 + e) * vn
    u = rel - vn * n + R * jnp.cross(n, w_in)               # contact-point slip
    need = -u / 2.5                                          # dv_t that ends in rolling
    cap = mu * jnp.abs(dvn)
    mag = jnp.linalg.norm(need)
    dvt = need * jnp.minimum(1.0, cap / jnp.maximum(mag, 1e-9))
    v_out = v_in + dvn * n + dvt
    return v_out, w_in - (1.5 / R) * jnp.cross(n, dvt)


def _frame_of(n):
    e1 = jnp.cross(_EZ, n)
    e1 = jnp.where(jnp.linalg.norm(e1) < 1e-6, jnp.asarray([1.0, 0.0, 0.0]), e1)
    e1 = e1 / jnp.linalg.norm(e1)
    return jnp.stack([e1, jnp.cross(n, e1), n], axis=1)     # columns; rot[:, 2] = the face normal


def _stroke(p_in, v_in, w_in, target, t_s, spin_mag, phi, cfg: PlayConfig):
    """Blade (normal n, velocity V) that sends a ball arriving at p_in with v_in, w_in to `target` in
    t_s with an exit spin of about spin_mag, the face tilted toward angle phi about the impulse.
    Returns (n, V, predicted exit velocity and spin)."""
    w_out = jnp.zeros(3)
    for _ in range(3):                                       # exit spin <-> exit velocity (Magnus)
        v_out = _shoot(p_in, target, t_s, w_out)
        dv = v_out - v_in
        d = dv / jnp.linalg.norm(dv)
        e1 = _EZ - jnp.dot(_EZ, d) * d
        e1 = e1 / jnp.linalg.norm(e1)
        a = jnp.cos(phi) * e1 + jnp.sin(phi) * jnp.cross(d, e1)
        g = -(1.5 / R) * jnp.linalg.norm(dv) * jnp.cross(a, d)   # spin change per unit sin(tilt)
        gg, wg = jnp.dot(g, g), jnp.dot(w_in, g)
        disc = wg * wg - gg * (jnp.dot(w_in, w_in) - spin_mag ** 2)
        s = (-wg + jnp.sqrt(jnp.maximum(disc, 0.0))) / gg
        s = jnp.clip(s, 0.02, 0.6)
        n = jnp.sqrt(1.0 - s * s) * d + s * a
        w_out = w_in + s * g
    e = cfg.racket_restitution
    vn = (jnp.dot(v_out, n) + e * jnp.dot(v_in, n)) / (1.0 + e)
    v_t = v_out - jnp.dot(v_out, n) * n
    vel = vn * n + v_t + R * jnp.cross(n, w_out)             # the ball rolls on the face at exit
    return n, vel, v_out, w_out


def _crossing_height(path):
    """Height (m) of the path (K, 3) where it crosses y = 0 (-1 if it does not)."""
    y = path[:, 1]
    cross = (y[:-1] * y[1:] <= 0) & (y[:-1] != y[1:])
    k = jnp.argmax(cross)
    f = y[k] / jnp.where(cross[k], y[k] - y[k + 1], 1.0)
    return jnp.where(jnp.any(cross), path[k, 2] + f * (path[k + 1, 2] - path[k, 2]), -1.0)


def _landing(path):
    """First point (3,) of a path where the ball comes down to the table level (NaN-free: the last
    point if it never does) and whether it did."""
    down = path[1:, 2] <= R
    k = jnp.argmax(down)
    return path[k + 1], jnp.any(down)


def _on_half(p, side, margin=0.12):
    """p (3,) lands on the half of `side` (+1: y > 0) at least `margin` m inside it and past the net."""
    return ((side * p[1] > 0.2) & (side * p[1] < HALF_L - margin) & (jnp.abs(p[0]) < HALF_W - margin))


def _plan(key, p_hit, v_in, w_in, t_hit, side, serve, cfg: PlayConfig):
    """The stroke of the player at `side` (sign of its y) meeting the ball at p_hit at t_hit:
    returns a plan dict and whether any aim candidate was valid."""
    k = 24
    ks = jax.random.split(key, 6)
    spin_mag = jax.random.uniform(ks[0], (k,), minval=cfg.spin_radps[0], maxval=cfg.spin_radps[1])
    phi = jax.random.uniform(ks[1], (k,), minval=-math.pi, maxval=math.pi)
    tx = jax.random.uniform(ks[2], (k,), minval=-0.5, maxval=0.5)
    # serve: the first bounce on the own half; a stroke: the landing on the far half
    ty = jnp.where(serve, jax.random.uniform(ks[3], (k,), minval=0.5, maxval=1.05) * side,
                   -jax.random.uniform(ks[3], (k,), minval=0.5, maxval=1.05) * side)
    tt = jnp.where(serve, jax.random.uniform(ks[4], (k,), minval=0.08, maxval=0.25),
                   jax.random.uniform(ks[4], (k,), minval=0.4, maxval=0.65))

    def one(sm, ph, x, y, t):
        target = jnp.stack([x, y, jnp.asarray(R)])
        n, vel, v_out, w_out = _stroke(p_hit, v_in, w_in, target, t, sm, ph, cfg)
        _, vb, path1, _ = _fly(p_hit, v_out, w_out, t / 48, 48)
        # a serve: its own bounce, then the flight over the net
        vb2, wb2 = _impulse(vb, w_out, _EZ, jnp.zeros(3), cfg.table_restitution, cfg.table_friction)
        _, _, path2, _ = _fly(target, vb2, wb2, 0.01, 90)
        land2, down2 = _landing(path2[2:])
        ok_serve = down2 & _on_half(land2, -side) & (_crossing_height(path2) > C.NET_HEIGHT_M + R + 0.015)
        ok_stroke = _crossing_height(path1) > C.NET_HEIGHT_M + R + 0.04
        ok = jnp.where(serve, ok_serve, ok_stroke) & (jnp.linalg.norm(w_out) < 1.3 * cfg.spin_radps[1])
        return ok, n, vel, v_out, w_out

    ok, n, vel, v_out, w_out = jax.vmap(one)(spin_mag, phi, tx, ty, tt)
    i = jnp.argmax(ok)
    n_i = n[i]
    plan = dict(active=jnp.asarray(True), t_hit=t_hit, centre=p_hit - (R + _P.paddle_half_thickness_m) * n_i,
                vel=vel[i], rot=_frame_of(n_i), side=jnp.asarray(side, jnp.float32), aim_v=v_out[i], aim_w=w_out[i])
    return plan, jnp.any(ok), w_out[i]


def _idle_plan():
    return dict(active=jnp.asarray(False), t_hit=jnp.asarray(0.0), centre=jnp.asarray(PARK),
                vel=jnp.zeros(3), rot=jnp.eye(3), side=jnp.asarray(0.0), aim_v=jnp.zeros(3), aim_w=jnp.zeros(3))


def _pose(plan, t):
    c = plan["centre"] + plan["vel"] * (t - plan["t_hit"])
    return jnp.where(plan["active"], c, jnp.asarray(PARK)), plan["rot"]


def _receive(key, pos, vel, spin, t, side, cfg: PlayConfig):
    """The receiver's stroke, planned from the ball just after its bounce on the receiver's half:
    meet it 0-60 ms after its apex (the flight predicted by the RK4 of the same air model)."""
    h, n = 0.0025, 240
    _, _, path, vpath = _fly(pos, vel, spin, h, n)
    k_apex = jnp.argmax(vpath[:, 2] <= 0)
    delay = jax.random.uniform(jax.random.fold_in(key, 1), minval=0.0, maxval=0.06)
    k_hit = jnp.clip(k_apex + jnp.round(delay / h).astype(jnp.int32), 1, n)
    # never below 8 cm over the table plane
    k_low = jnp.argmax((path[:, 2] < 0.08) & (jnp.arange(n + 1) > k_apex))
    k_hit = jnp.where((k_low > 0) & (k_low < k_hit), k_low, k_hit)
    return _plan(jax.random.fold_in(key, 2), path[k_hit], vpath[k_hit], spin, t + k_hit * h, side, False, cfg)


# ------------------------------------------------------------------ the rally
def _rally(sim: bm.MjxBall, cfg: PlayConfig, key):
    """One rally's start (jit/vmap): the toss, the serve's plan, MjxBall's state. Returns (the frame
    loop's carry, (toss position, toss velocity, the server's side))."""
    ks = jax.random.split(key, 8)
    side = jnp.where(jax.random.bernoulli(ks[0]), 1.0, -1.0)          # the server's end
    u = lambda k, a, b: jax.random.uniform(k, minval=a, maxval=b)  # noqa: E731
    p0 = jnp.stack([u(ks[1], -0.5, 0.5), side * (HALF_L + u(ks[2], 0.08, 0.28)), u(ks[3], 0.12, 0.2)])
    rise = u(ks[4], *cfg.toss_m)
    v0 = jnp.stack([u(ks[5], -0.1, 0.1), -side * u(ks[5], 0.0, 0.15), jnp.sqrt(2 * G * rise)])
    # the serve meets the ball on its way down, 13-23 cm above the hand (28-43 cm above the table:
    # lower contacts leave almost no serve that clears the net after its own-half bounce)
    _, _, path, vpath = _fly(p0, v0, jnp.zeros(3), 0.0025, 400)
    z_hit = p0[2] + u(ks[6], 0.13, 0.23)
    k_hit = jnp.argmax((vpath[:, 2] < 0) & (path[:, 2] <= z_hit))
    plan, ok0, _ = _plan(ks[7], path[k_hit], vpath[k_hit], jnp.zeros(3), k_hit * 0.0025, side, True, cfg)
    pos_pad, rot_pad = _pose(plan, 0.0)
    st = sim.init(p0, v0, jnp.zeros(3), pos_pad, rot_pad)
    carry0 = dict(st=st, plan=plan, hitter=jnp.asarray(0.0), hits=jnp.asarray(0), recv_bounces=jnp.asarray(0),
                  own_bounces=jnp.asarray(0), alive=jnp.asarray(True), planned=jnp.asarray(True), k=jnp.asarray(0),
                  key=jax.random.fold_in(key, 99), plan_fail=jnp.asarray(0) + (~ok0))

    return carry0, (p0, v0, side)


def _frame(sim: bm.MjxBall, cfg: PlayConfig, c):
    """One camera frame of one rally: the step, its events and bookkeeping. Returns (carry, frame
    record, whether the receiver plans now, what it plans from)."""
    dt = cfg.frame_s
    t0 = c["k"] * dt
    a0, r0 = _pose(c["plan"], t0)
    a1, r1 = _pose(c["plan"], t0 + dt)
    st, ev = sim.step(c["st"], a0, r0, a1, r1, dt)
    pos, vel, spin = sim.ball(st)
    hit = ev.paddle_hit & c["alive"]
    hitter = jnp.where(hit, c["plan"]["side"], c["hitter"])
    hits = c["hits"] + hit
    bounce = ev.table_bounce & c["alive"]
    recv_side = -hitter
    on_recv = bounce & (ev.table_bounce_pos[1] * recv_side > 0)
    on_own = bounce & (ev.table_bounce_pos[1] * recv_side <= 0)
    recv_b = jnp.where(hit, 0, c["recv_bounces"] + on_recv)
    own_b = jnp.where(hit, 0, c["own_bounces"] + on_own)
    planned = jnp.where(hit, False, c["planned"])
    # a serve's own-half bounce is legal; any other own-half bounce or a second far bounce: no return
    legal = (own_b <= jnp.where(hits == 1, 1, 0)) & (recv_b == 1)
    want = c["alive"] & (hits >= 1) & (hits < cfg.strokes) & ~planned & legal & (vel[2] > 0.2) & (pos[2] > R + 0.01)
    dead = ev.floor_hit | ev.net_hit | ev.nonfinite | (jnp.abs(pos[1]) > 4.0)
    alive = c["alive"] & ~dead
    out = dict(pos=pos, vel=vel, spin=spin, alive=alive, hit=hit, bounce=bounce,
               bounce_pos=ev.table_bounce_pos, net_hit=ev.net_hit & c["alive"], floor_hit=ev.floor_hit & c["alive"],
               hitter=hitter, planned_now=want, aim_v=c["plan"]["aim_v"], aim_w=c["plan"]["aim_w"])
    c = dict(c, st=st, hitter=hitter, hits=hits, recv_bounces=recv_b, own_bounces=own_b, alive=alive,
             planned=planned | want, k=c["k"] + 1)
    return c, out, want, (jax.random.fold_in(c["key"], c["k"]), pos, vel, spin, t0 + dt, recv_side)


def simulate(cfg: PlayConfig, seed: int) -> dict:
    """All rallies (numpy): per frame (N, K, ...) the truth, and per rally the toss state, server
    side, pass-throughs and failed aims. Frame k is the state at (k + 1) frame_s after the toss.
    The frames are one lax.scan over the vmapped rallies; a frame in which some rally's receiver
    plans runs the (vmapped) planner under lax.cond, the others skip it."""
    sim = bm.MjxBall(bm.MjxBallParams(gated=False))
    keys = jax.random.split(jax.random.PRNGKey(seed), cfg.n_rallies)
    n_frames = int(round(cfg.duration_s / cfg.frame_s))

    def run(keys):
        carry0, (p0, v0, side) = jax.vmap(lambda k: _rally(sim, cfg, k))(keys)

        def frame(c, _):
            c, out, want, args = jax.vmap(lambda ci: _frame(sim, cfg, ci))(c)

            def plan_all(_):
                return jax.vmap(lambda *a: _receive(*a, cfg)[:2])(*args)

            def no_plan(_):
                return jax.vmap(lambda _k: (_idle_plan(), jnp.asarray(True)))(args[0])

            new_plan, ok = jax.lax.cond(jnp.any(want), plan_all, no_plan, None)
            sel = lambda a, b: jnp.where(want.reshape(want.shape + (1,) * (a.ndim - 1)), a, b)  # noqa: E731
            c = dict(c, plan=jax.tree.map(sel, new_plan, c["plan"]), plan_fail=c["plan_fail"] + (want & ~ok))
            return c, out

        c, out = jax.lax.scan(frame, carry0, None, length=n_frames)
        out = {k: jnp.swapaxes(v, 0, 1) for k, v in out.items()}
        out.update(p0=p0, v0=v0, server=side, n_pass_throughs=c["st"].n_pass_throughs, plan_fail=c["plan_fail"])
        return out

    out = jax.jit(run)(keys)
    return {k: np.asarray(v) for k, v in out.items()}


# ------------------------------------------------------------------ truth per flight
def flights(truth: dict, cfg: PlayConfig) -> list[list[dict]]:
    """Per rally, per racket hit: its time (s after the toss, the frame the contact began in), the
    player's side, the spin (rad/s, world) two frames after the contact began (no bounce between),
    the exit velocity there, and whether the ball then crossed the net and landed on the far half."""
    out = []
    dt = cfg.frame_s
    for i in range(truth["pos"].shape[0]):
        alive, hit = truth["alive"][i], truth["hit"][i]
        idx = np.flatnonzero(hit)
        rally = []
        for j, k in enumerate(idx):
            k2 = min(k + 2, len(alive) - 1)
            end = idx[j + 1] if j + 1 < len(idx) else len(alive)
            side = float(truth["hitter"][i, k])
            b = np.flatnonzero(truth["bounce"][i, k:end]) + k
            far = [int(x) for x in b if truth["bounce_pos"][i, x, 1] * side < 0]
            rally.append(dict(t_hit_s=round(float((k + 1) * dt), 4), side=side,
                              spin_radps=[round(float(x), 3) for x in truth["spin"][i, k2]],
                              spin_magnitude_radps=round(float(np.linalg.norm(truth["spin"][i, k2])), 2),
                              exit_velocity_mps=[round(float(x), 4) for x in truth["vel"][i, k2]],
                              aimed_spin_radps=[round(float(x), 3) for x in truth["aim_w"][i, k]],
                              aimed_exit_velocity_mps=[round(float(x), 4) for x in truth["aim_v"][i, k]],
                              bounce_t_s=[round(float((x + 1) * dt), 4) for x in b],
                              returned=bool(far) and bool(alive[min(far[0], len(alive) - 1)])))
        out.append(rally)
    return out


def _to_table(p, v, w, h):
    """Free flight (numpy RK4, the same air) from (p, v) in steps of h s (negative: backward) until
    the ball touches the table plane (centre at the radius): the velocity there."""
    def acc(v):
        return np.array([0.0, 0.0, -G]) - _P.drag_kd_per_m * np.linalg.norm(v) * v + _P.magnus_km * np.cross(w, v)

    for _ in range(int(0.02 / abs(h))):
        if p[2] <= R:
            return v
        k1p, k1v = v, acc(v)
        k2p, k2v = v + 0.5 * h * k1v, acc(v + 0.5 * h * k1v)
        k3p, k3v = v + 0.5 * h * k2v, acc(v + 0.5 * h * k2v)
        k4p, k4v = v + h * k3v, acc(v + h * k3v)
        p, v = p + h / 6 * (k1p + 2 * k2p + 2 * k3p + k4p), v + h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v)
    return None


def physics_checks(truth: dict, cfg: PlayConfig) -> dict:
    """Table-bounce normal restitution (vz after / before at the contact: the frames either side of
    the bounce's frame flown to the table plane by RK4 of the same air), strokes returned,
    pass-throughs, spins after the hits."""
    e = []
    for i, k in zip(*np.nonzero(truth["bounce"])):
        if k < 1 or k + 1 >= truth["vel"].shape[1] or not truth["alive"][i, k + 1]:
            continue
        if truth["hit"][i, k - 1:k + 2].any() or truth["bounce"][i, k - 1] or truth["bounce"][i, k + 1]:
            continue
        f = lambda j, h: _to_table(truth["pos"][i, j].astype(float), truth["vel"][i, j].astype(float),  # noqa: E731
                                   truth["spin"][i, j].astype(float), h)
        vin, vout = f(k - 1, 2e-5), f(k + 1, -2e-5)
        if vin is not None and vout is not None and vin[2] < -0.5:
            e.append(-vout[2] / vin[2])
    fl = flights(truth, cfg)
    spins = np.asarray([f["spin_magnitude_radps"] for r in fl for f in r]) if any(fl) else np.zeros(0)
    n_hits = sum(len(r) for r in fl)
    returned = sum(f["returned"] for r in fl for f in r)
    e = np.asarray(e)
    return dict(n_rallies=int(truth["pos"].shape[0]), n_racket_hits=int(n_hits),
                hits_per_rally=[len(r) for r in fl], returned_fraction=round(returned / max(n_hits, 1), 3),
                n_table_bounces=int((truth["bounce"]).sum()), n_net_hits=int(truth["net_hit"].sum()),
                n_pass_throughs=int(truth["n_pass_throughs"].sum()), aim_failures=int(truth["plan_fail"].sum()),
                restitution_median=round(float(np.median(e)), 4) if e.size else None,
                restitution_p10_p90=[round(float(x), 4) for x in np.percentile(e, [10, 90])] if e.size else None,
                n_restitution=int(e.size),
                spin_after_hit_radps_min_median_max=[round(float(x), 1) for x in (spins.min(), np.median(spins), spins.max())]
                if spins.size else None)


# ------------------------------------------------------------------ camera and files
def lab_transform(cfg: PlayConfig, seed: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(rot (3, 3), offset (3,) m, yaw deg): lab = rot @ world + offset."""
    rng = np.random.default_rng([seed, 7])
    yaw = rng.uniform(*cfg.yaw_deg) * rng.choice([-1.0, 1.0])
    c, s = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
    rot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    r, a = rng.uniform(*cfg.offset_m), rng.uniform(0, 2 * math.pi)
    return rot, np.array([r * math.cos(a), r * math.sin(a), cfg.lab_height_m]), yaw


def record(truth: dict, cfg: PlayConfig, seed: int):
    """The camera's rows (traj_id, t, x, y, z) in the lab frame, and per row whether it is a false
    detection. t: s after the toss."""
    rng = np.random.default_rng([seed, 11])
    rot, off, _ = lab_transform(cfg, seed)
    dt = cfg.frame_s
    lo, hi = np.array([-1.6, -2.7, -0.2]), np.array([1.6, 2.7, 1.2])
    rows, false_flags = [], []
    for i in range(truth["pos"].shape[0]):
        alive = truth["alive"][i]
        n = len(alive)
        t = (np.arange(n) + 1) * dt
        p = truth["pos"][i] + rng.normal(0.0, cfg.noise_m, (n, 3))
        keep = alive & (rng.random(n) >= cfg.missing_fraction)
        fake = alive & (rng.random(n) < cfg.false_fraction)
        items = [(t[k], p[k], False) for k in np.flatnonzero(keep)]
        items += [(t[k] + dt * rng.uniform(0.2, 0.8), rng.uniform(lo, hi), True) for k in np.flatnonzero(fake)]
        items.sort(key=lambda x: x[0])
        for tk, pk, f in items:
            q = rot @ pk + off
            rows.append((f"r{i:02d}", tk, *q))
            false_flags.append(f)
    return rows, np.asarray(false_flags)


def write_play_set(out_dir, cfg: PlayConfig = PlayConfig(), seed: int = 0) -> dict:
    """Simulate, record and write play.csv (ttjax sysid's columns), truth.json (per flight, the frame
    transform, the physics checks) and truth.npz (per frame). Returns the truth JSON's dict."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    truth = simulate(cfg, seed)
    sim_s = time.time() - t0
    rows, false_flags = record(truth, cfg, seed)
    lines = ["traj_id,t,x,y,z"] + [f"{r[0]},{r[1]:.6f},{r[2]:.5f},{r[3]:.5f},{r[4]:.5f}" for r in rows]
    (out_dir / "play.csv").write_text("\n".join(lines) + "\n")
    rot, off, yaw = lab_transform(cfg, seed)
    info = dict(config=dataclasses.asdict(cfg), seed=seed, simulate_s=round(sim_s, 1),
                lab_from_world=dict(rot=rot.round(9).tolist(), offset_m=off.round(6).tolist(), yaw_deg=round(yaw, 4)),
                n_rows=len(rows), n_false_detections=int(false_flags.sum()),
                physics=physics_checks(truth, cfg), servers=truth["server"].tolist(),
                flights=flights(truth, cfg))
    (out_dir / "truth.json").write_text(json.dumps(info, indent=1) + "\n")
    np.savez_compressed(out_dir / "truth.npz", **{k: truth[k] for k in ("pos", "vel", "spin", "alive", "hit", "bounce")},
                        frame_s=cfg.frame_s, false_detection=false_flags)
    return info


def main(argv=None) -> None:
    """`python -m ttjax.cell.play_synth OUT [--rallies N ...]`: write a play set (play.csv, its copy cut
    at the true racket hits, truth.json, truth.npz) into OUT; with `--score SYSID_OUT`: instead compare
    the sysid run in SYSID_OUT with the truth in OUT and write SYSID_OUT/play_score.json."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--rallies", type=int, default=PlayConfig.n_rallies)
    ap.add_argument("--strokes", type=int, default=PlayConfig.strokes)
    ap.add_argument("--duration-s", type=float, default=PlayConfig.duration_s)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--score", metavar="SYSID_OUT", default=None)
    a = ap.parse_args(argv)
    if a.score:
        s = score(a.out, a.score)
        (Path(a.score) / "play_score.json").write_text(json.dumps(s, indent=1, default=float) + "\n")
        print(json.dumps(s, indent=1, default=float))
        return
    info = write_play_set(a.out, PlayConfig(n_rallies=a.rallies, strokes=a.strokes, duration_s=a.duration_s), a.seed)
    write_cut_at_hits(a.out)
    print(json.dumps({k: info[k] for k in ("simulate_s", "n_rows", "n_false_detections", "physics")}, indent=1))




def write_cut_at_hits(play_dir) -> Path:
    """play_cut_at_hits.csv beside play.csv: the same rows, each rally cut at its true racket hits
    (ids rXX_fK; the frame a contact began in, and the one before it, dropped). What `ttjax sysid`
    makes of it is the play set with a perfect segmentation at the rackets: the model's part of the
    gap, apart from the segmentation's."""
    play_dir = Path(play_dir)
    truth = json.loads((play_dir / "truth.json").read_text())
    dt = truth["config"]["frame_s"]
    lines = ["traj_id,t,x,y,z"]
    for rally, rows in _rows_by_rally(play_dir / "play.csv").items():
        hits = np.asarray([f["t_hit_s"] for f in truth["flights"][int(rally[1:])]])
        for t, x, y, z in rows:
            if np.any(np.abs(t - hits + dt / 2) < dt * 0.999):
                continue
            lines.append(f"{rally}_f{int(np.sum(hits < t))},{t:.6f},{x:.5f},{y:.5f},{z:.5f}")
    path = play_dir / "play_cut_at_hits.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


# ------------------------------------------------------------------ scoring a sysid run on the set
def _rows_by_rally(csv_path):
    import csv

    rows: dict[str, list] = {}
    with open(csv_path) as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["traj_id"], []).append((float(r["t"]), float(r["x"]), float(r["y"]), float(r["z"])))
    return {k: np.asarray(v) for k, v in rows.items()}


def _locate(piece_t, piece_p, rally_rows):
    """The time (s after the toss) of a fitted piece's first point: the rally row from which the
    piece's times and its distances to its first point (frame-free) both match."""
    t_r, p_r = rally_rows[:, 0], rally_rows[:, 1:]
    m = min(len(piece_t), 8)
    for j in range(len(t_r)):
        want = t_r[j] + piece_t[:m]
        idx = np.searchsorted(t_r, want - 1e-6)
        if np.any(idx >= len(t_r)) or np.any(np.abs(t_r[np.minimum(idx, len(t_r) - 1)] - want) > 2e-6):
            continue
        d_piece = np.linalg.norm(piece_p[:m] - piece_p[0], axis=1)
        d_rows = np.linalg.norm(p_r[idx] - p_r[idx[0]], axis=1)
        if np.all(np.abs(d_piece - d_rows) < 2e-4):
            return float(t_r[j])
    return None


def _kabsch(a, b):
    """rot, off with b ~ rot @ a + off (least squares)."""
    ca, cb = a.mean(0), b.mean(0)
    u, _, vt = np.linalg.svd((a - ca).T @ (b - cb))
    d = np.sign(np.linalg.det(vt.T @ u.T))
    rot = vt.T @ np.diag([1.0, 1.0, d]) @ u.T
    return rot, cb - rot @ ca


def score(play_dir, out_dir) -> dict:
    """What `ttjax sysid play.csv --out out_dir` made of the play set in `play_dir`: its cuts against
    the true racket hits, the held-out error against the floor, the forecast, the fitted spins
    against the true ones (rotated into the fit's frame by the frame that maps the true positions
    onto the fitted pieces' points), the values on a bound."""
    play_dir, out_dir = Path(play_dir), Path(out_dir)
    truth = json.loads((play_dir / "truth.json").read_text())
    frames = np.load(play_dir / "truth.npz")
    rep = json.loads((out_dir / "report.json").read_text())
    fit = np.load(out_dir / "fit.npz")
    rows = _rows_by_rally(play_dir / "play.csv")
    dt = float(frames["frame_s"])
    slots = {s.split(":")[0]: (int(s.split(":")[1]), int(s.split(":")[2])) for s in fit["local_slots"]}
    a, n = slots["spin0_radps"]
    spin_fit = fit["final_local"][:, a:a + n]
    floor = float(fit["noise_floor_m"])
    pieces, world_pts, fit_pts = [], [], []
    for i, tid in enumerate(fit["traj_id"]):
        rally = str(tid).split("/")[0].split("_")[0]
        ri = int(rally[1:])
        k_valid = int(np.max(np.flatnonzero(fit["inlier"][i] | (fit["t_s"][i] > 0)))) + 1
        t_p, p_p = fit["t_s"][i][:k_valid], fit["pos_m"][i][:k_valid]
        t0 = _locate(t_p, p_p, rows[rally])
        hits = [f["t_hit_s"] for f in truth["flights"][ri]]
        rec = dict(id=str(tid), rally=ri, t0_s=t0, n_points=int(k_valid))
        if t0 is not None:
            t1 = t0 + float(t_p[-1])
            rec["t1_s"] = t1
            rec["hits_inside"] = [h for h in hits if t0 + 0.008 < h - dt / 2 < t1 - 0.008]
            kf = np.rint((t0 + t_p) / dt).astype(int) - 1
            on_grid = (np.abs((t0 + t_p) / dt - np.rint((t0 + t_p) / dt)) < 1e-3) & fit["inlier"][i][:k_valid]
            world_pts.append(frames["pos"][ri][kf[on_grid]])
            fit_pts.append(p_p[on_grid])
            k0 = int(np.rint(t0 / dt)) - 1
            rec["spin_true_world"] = frames["spin"][ri][k0]
            before = [h for h in hits if h <= t0 + dt]
            rec["after_hit"] = bool(before)
        cnt = max(int(fit["final_count"][i]), 1)
        rec["holdout_rmse_m"] = float(np.sqrt(fit["final_holdout_sse"][i] / cnt))
        rec["spin_fit"] = spin_fit[i]
        pieces.append(rec)
    rot, off = _kabsch(np.concatenate(world_pts), np.concatenate(fit_pts))
    resid = np.concatenate(fit_pts) - (np.concatenate(world_pts) @ rot.T + off)
    located = [p for p in pieces if p["t0_s"] is not None]
    clean = [p for p in located if not p["hits_inside"] and p["after_hit"]]
    spin_t = np.asarray([rot @ p["spin_true_world"] for p in clean]).reshape(-1, 3)
    spin_f = np.asarray([p["spin_fit"] for p in clean]).reshape(-1, 3)

    def corr(x, y):
        return float(np.corrcoef(x, y)[0, 1]) if len(x) > 2 and np.std(x) > 0 and np.std(y) > 0 else None

    n_true_flights = sum(len(r) + 1 for r in truth["flights"])
    fin = rep["final"]
    return dict(
        n_rallies=len(truth["flights"]), n_racket_hits=sum(len(r) for r in truth["flights"]),
        n_true_flights=n_true_flights, n_pieces=len(pieces), n_located=len(located),
        n_pieces_with_uncut_hits=sum(bool(p["hits_inside"]) for p in located),
        n_uncut_hits=sum(len(p["hits_inside"]) for p in located),
        n_clean_after_hit=len(clean),
        frame_fit_residual_rms_m=float(np.sqrt(np.mean(resid ** 2))),
        fit_frame_from_world=dict(yaw_deg=math.degrees(math.atan2(rot[1, 0], rot[0, 0])), offset_m=off.tolist(),
                                  tilt_deg=math.degrees(math.acos(min(1.0, abs(rot[2, 2]))))),
        noise_floor_m=floor, holdout_rmse_m=fin["holdout_rmse_m"], holdout_over_floor=fin["holdout_rmse_m"] / floor,
        forecast_before_m=rep["baseline"]["forecast_rmse_m"], forecast_after_m=fin["forecast_rmse_m"],
        forecast_reduction=1.0 - fin["forecast_rmse_m"] / rep["baseline"]["forecast_rmse_m"],
        effects=fin["terms"]["effects"], unexplained=rep["unexplained"],
        on_bounds=rep["diagnosis"].get("on_bounds"), flagged=len(rep["diagnosis"].get("flagged_flights") or []),
        spin_r_components=corr(spin_t.ravel(), spin_f.ravel()),
        spin_r_magnitude=corr(np.linalg.norm(spin_t, axis=1), np.linalg.norm(spin_f, axis=1)),
        spin_true_median_radps=float(np.median(np.linalg.norm(spin_t, axis=1))) if len(clean) else None,
        spin_fit_median_radps=float(np.median(np.linalg.norm(spin_f, axis=1))) if len(clean) else None,
        spin_fit_max_radps=float(np.max(np.linalg.norm(spin_fit, axis=1))),
        piece_holdout_over_floor_p50_p90_max=[float(x) for x in np.percentile(
            [p["holdout_rmse_m"] / floor for p in pieces], [50, 90, 100])],
        pieces_over_3x_floor=sum(p["holdout_rmse_m"] > 3 * floor for p in pieces),
        pieces_over_3x_floor_with_uncut_hit=sum(p["holdout_rmse_m"] > 3 * floor and bool(p.get("hits_inside"))
                                                for p in pieces),
        wall_time_s=rep["diagnosis"].get("wall_time_s"))


if __name__ == "__main__":
    main()
