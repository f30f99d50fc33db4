"""The cell's MuJoCo ball stepped finely only where a contact can happen (contact-gated stepping).

ttjax.cell.ball_mjx steps the ball model at `dt_s` (12.5 us: the convergence bar) all the time: a
75 Hz policy step is ~1,070 sequential mjx.steps, and on a GPU each costs ~0.9 ms however few envs
it carries (kernel launches and the Newton solver's loops), so the cell ran at ~5k policy steps/s at
16,384 envs (H200, 2026-12-24). Yet a ball spends ~97 % of a rally in the air, where no contact
can act and its motion is an ODE (gravity, drag, Magnus). Here, over one policy step of S robot
steps (the paddle's path known: the robot is stepped first, and the ball cannot push it):

1. free flight: each env's ball is advanced by conservative advancement. A step is as long as no
   surface (table and net boxes, floor plane, the paddle blade at its pose along the path) can
   come within half the gate margin of the ball: the step h keeps |v_rel| h + a h^2 / 2 below the
   gap, with v_rel the ball's speed relative to the surface (the paddle's linear velocity plus its
   angular speed times the blade's outer radius) and a a bound on the ball's acceleration. The
   ODE is integrated by RK4 (the same forces the model applies through `xfrc_applied`; no torque,
   so the spin is constant and the orientation turns at it exactly), stopping at every robot-step
   boundary, where the ball's position is recorded for the observation line and the recorders.
2. an env whose ball is within `gate_margin_m` of a surface is queued; up to a capacity of queued
   envs (a fraction of the batch) are gathered into a compact batch for a window: chunks of
   `window_chunk_substeps` substeps, each an mjx.step at the fine step (the robot step cut into
   ceil(robot dt / dt_s) equal parts, as ball_mjx) while the ball is in contact or within the
   margin, with contacts, events and pass-through checks exactly as ball_mjx's substep, and a
   free-flight step as in 1 once it is clear again. The window ends after the first chunk in
   which none of its envs needed MuJoCo's step (or at window_s), so it lasts as long as its
   slowest contact. They are scattered back; envs still short of the step's end go back to 1.
   A first touch of a `stop_surfaces` surface (net, floor: they end a cell episode) ends the
   env's step where it began: MuJoCo need not resolve a contact nobody reads (the floor's 1.9 ms
   is the longest), and the cameras see no ball after it.
3. repeated until every env has reached the step's end. An env that needs more than
   `max_windows` windows in one policy step (a ball resting or rolling on a surface) is
   stopped there and reported `unresolved`: the env counts it as a ball fault, never trains on it.

Under `jax.vmap` (the envs, as every trainer runs them) a custom batching rule
(jax.custom_batching.custom_vmap) does the gather/scatter and the batch-level loops; one env alone
runs the same code with a batch of one. The windows hold the only mjx.steps, so a policy step
costs its windows' substeps in sequence instead of ~1,070 (at 16,384 envs on an H100: 250 over 2.3
rounds of windows, 102,452 policy steps/s with the defaults; 1.16M with the analytic ball on an H200,
so the windows are ~90 % of the cost), on a fraction of the envs (the cell's `ball_windows`,
`ball_window_rounds` and `ball_window_substeps` metrics count them). The sequence is set by the
slowest env: the most windows one env takes in a policy step is 2.3 on average, and a window lasts
about one contact (1.1-1.3 ms, ~90-105 substeps); which contacts chain is not yet measured.

Equivalence with stepping finely everywhere: experiments/bench/cell_ball_convergence.py runs the
36 table and 36 paddle impacts through both; see its output for the numbers.
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from flax import struct
from jax import custom_batching
from mujoco import mjx

from ttjax import constants as C
from ttjax import rotation
from ttjax.cell import ball_mjx as bm

N_SURF = len(bm.SURFACES)


@struct.dataclass
class GatedState:
    """One env's ball between policy steps: qpos (7,) position (m) and wxyz orientation; qvel (6,)
    world velocity (m/s) and body-frame spin (rad/s); in_contact (4,) bool per SURFACES (a contact
    spanning steps is one event); n_pass_throughs int32 over the episode."""

    qpos: jax.Array
    qvel: jax.Array
    in_contact: jax.Array
    n_pass_throughs: jax.Array


def _segments(pos, rot, dt_r: float):
    """Paddle path (S+1, 3) m and (S+1, 3, 3) -> per robot step: start position, linear velocity,
    start orientation (wxyz), body-frame angular velocity (rad/s), as ball_mjx.MjxBall.step."""
    q = jax.vmap(rotation.mat_to_quat)(rot)
    q0, q1 = q[:-1], q[1:]
    q1 = q1 * jnp.where(jnp.sum(q0 * q1, -1, keepdims=True) < 0, -1.0, 1.0)
    q_rel = rotation.quat_mul(q0 * jnp.asarray([1.0, -1.0, -1.0, -1.0]), q1)
    q_rel = q_rel * jnp.where(q_rel[:, :1] < 0, -1.0, 1.0)
    w_loc = jax.vmap(rotation.quat_log)(q_rel) / dt_r
    return pos[:-1], (pos[1:] - pos[:-1]) / dt_r, q0, w_loc


def _paddle_at(seg, S: int, kk, tau):
    """The paddle of robot step kk, tau s into it: (position (3,), wxyz orientation, linear velocity,
    body-frame angular velocity), from `_segments`' arrays."""
    p0, vseg, q0, wseg = seg
    oh = jax.nn.one_hot(kk, S, dtype=jnp.float32)
    pv, wl = oh @ vseg, oh @ wseg
    return oh @ p0 + pv * tau, rotation.quat_mul(oh @ q0, rotation.quat_exp(wl * tau)), pv, wl


def _box_sdf(p, c, h):
    q = jnp.abs(p - c) - h
    return jnp.linalg.norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q), 0.0)


class GatedMjxBall:
    """The MuJoCo ball of `bm.MjxBallParams`, advanced a policy step at a time (`advance`)."""

    kind = "mjx"

    def __init__(self, params: bm.MjxBallParams = bm.MjxBallParams()):
        self.sim = bm.MjxBall(params)
        self.params = p = params
        self.model = self.sim.model
        self._d0 = mjx.make_data(self.model)
        hx, hy, hz = C.TABLE_HALF_WIDTH_M, C.TABLE_HALF_LENGTH_M, 0.0125
        self._table = (jnp.asarray([0.0, 0.0, -hz], jnp.float32), jnp.asarray([hx, hy, hz], jnp.float32))
        nh = p.net_height_m / 2
        self._net = (jnp.asarray([0.0, 0.0, nh], jnp.float32),
                     jnp.asarray([p.net_half_span_m, p.net_half_thickness_m, nh], jnp.float32))
        n = bm.BLADE_SIDES
        self._blade_r = p.paddle_radius_m * math.sqrt(2 * math.pi / (n * math.sin(2 * math.pi / n)))  # circumradius
        self._blade_outer = math.hypot(self._blade_r, p.paddle_half_thickness_m)
        self._stop_mask = jnp.asarray([s in p.stop_surfaces for s in bm.SURFACES])
        self._advance = self._make_advance()

    # ----------------------------------------------------------- state I/O
    def init(self, pos, vel, spin, paddle_pos=None, paddle_rot=None) -> GatedState:
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return GatedState(qpos=jnp.concatenate([f(pos), jnp.asarray([1.0, 0.0, 0.0, 0.0], jnp.float32)]),
                          qvel=jnp.concatenate([f(vel), f(spin)]),     # identity orientation: local = world
                          in_contact=jnp.zeros(N_SURF, bool), n_pass_throughs=jnp.zeros((), jnp.int32))

    @staticmethod
    def ball(st: GatedState):
        """(pos (3,) m, vel (3,) m/s, world-frame spin (3,) rad/s)."""
        return st.qpos[0:3], st.qvel[0:3], rotation.quat_to_mat(st.qpos[3:7]) @ st.qvel[3:6]

    # ----------------------------------------------------------- per-env pieces
    def _accel(self, v, w_world):
        p = self.params
        return jnp.asarray([0.0, 0.0, -p.gravity_mps2], jnp.float32) + bm.air_accel(p, v, w_world)

    def _gap_step(self, x, v, w_world, pad_pos, pad_quat, pad_v, pad_w_norm):
        """(min gap to any surface (m), longest safe free-flight step (s))."""
        p = self.params
        r = p.ball_radius_m
        b = rotation.quat_to_mat(pad_quat).T @ (x - pad_pos)
        dc = jnp.stack([jnp.hypot(b[0], b[1]) - self._blade_r, jnp.abs(b[2]) - p.paddle_half_thickness_m])
        gaps = jnp.stack([_box_sdf(x, *self._table), jnp.linalg.norm(jnp.maximum(dc, 0.0)) + jnp.minimum(jnp.max(dc), 0.0),
                          _box_sdf(x, *self._net), x[2] - C.FLOOR_Z_M]) - r
        speed = jnp.linalg.norm(v)
        vrel = jnp.stack([speed, jnp.linalg.norm(v - pad_v) + pad_w_norm * self._blade_outer, speed, speed])
        a = 2.0 * (p.gravity_mps2 + p.drag_kd_per_m * speed * speed + p.magnus_km * jnp.linalg.norm(w_world) * speed)
        half = 0.5 * p.gate_margin_m
        g = jnp.maximum(gaps - half, 0.0)
        h = jnp.minimum(g / (2.0 * vrel + 1e-9), jnp.sqrt(g / (2.0 * a + 1e-9)))
        # A second bound where the ball is on the far side of a plane that holds the whole surface:
        # the table top (z = 0, the table below it), the floor, the net's faces (|y| = its half
        # thickness): the gap is at least the distance to that plane, which moves at the velocity's
        # normal component, so a ball leaving the table (or skimming it) takes long steps that the
        # speed bound above cuts into ~35 (the largest h with gap + v_n h - a h^2 / 2 >= half).
        y_side = jnp.sign(x[1])
        plane_gap = jnp.stack([x[2], jnp.full((), -1.0), jnp.abs(x[1]) - p.net_half_thickness_m, x[2] - C.FLOOR_Z_M]) - r
        v_n = jnp.stack([v[2], jnp.zeros(()), y_side * v[1], v[2]])
        gp = plane_gap - half
        h_plane = jnp.where(gp > 0, (v_n + jnp.sqrt(v_n * v_n + 2.0 * a * jnp.maximum(gp, 0.0))) / (a + 1e-9), 0.0)
        return jnp.min(gaps), jnp.min(jnp.maximum(h, h_plane))

    def _flight(self, x, v, quat, wloc, w_world, h):
        """Free flight over h s: RK4 of gravity, drag and Magnus (w_world constant: no torque acts), the
        orientation turned at the body-frame spin. Returns (position, velocity, orientation)."""
        def f(y):
            return jnp.concatenate([y[3:], self._accel(y[3:], w_world)])

        y0 = jnp.concatenate([x, v])
        k1 = f(y0)
        k2 = f(y0 + 0.5 * h * k1)
        k3 = f(y0 + 0.5 * h * k2)
        k4 = f(y0 + h * k3)
        y1 = y0 + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        quat1 = rotation.quat_mul(quat, rotation.quat_exp(wloc * h))
        return y1[:3], y1[3:], quat1 / jnp.linalg.norm(quat1)

    def _free_flight_iter(self, c, seg, S: int, dt_r: float):
        """One conservative-advancement step of one env (c: its carry dict): queued once within the
        gate margin of a surface, else moved by the longest safe step (cut at the robot-step boundary)."""
        p = self.params
        live = (c["k"] < S) & ~c["queued"]
        kk = jnp.minimum(c["k"], S - 1)
        pad_pos, pad_quat, pv, wl = _paddle_at(seg, S, kk, c["tau"])
        x, v, quat, wloc = c["qpos"][:3], c["qvel"][:3], c["qpos"][3:7], c["qvel"][3:6]
        w_world = rotation.quat_to_mat(quat) @ wloc
        gap, h_safe = self._gap_step(x, v, w_world, pad_pos, pad_quat, pv, jnp.linalg.norm(wl))
        queue = live & (gap <= p.gate_margin_m)
        left = dt_r - c["tau"]
        h = jnp.minimum(h_safe, left)
        reached = h_safe >= left
        move = live & ~queue

        x1, v1, quat1 = self._flight(x, v, quat, wloc, w_world, h)
        c = self._cross(c, x, x1, move)
        c = self._boundary(c, move & reached, x1, S)
        return c | {
            "qpos": jnp.where(move, jnp.concatenate([x1, quat1]), c["qpos"]),
            "qvel": jnp.where(move, jnp.concatenate([v1, wloc]), c["qvel"]),
            "tau": jnp.where(move, jnp.where(reached, 0.0, c["tau"] + h), c["tau"]),
            # A ball beyond the gate margin of every surface touches none.
            "in_contact": c["in_contact"] & ~move,
            "queued": c["queued"] | queue,
            "ff_iters": c["ff_iters"] + 1}

    @staticmethod
    def _cross(c, x0, x1, on):
        """The centre crossing y = 0 between x0 and x1 (toward +y: `cross_out`, with its height)."""
        y_cross, z = bm.centre_line_crossing(x0, x1)
        y_cross = on & y_cross
        out = y_cross & (x1[1] > x0[1])
        return c | {"any_cross": c["any_cross"] | y_cross, "cross_out": c["cross_out"] | out,
                    "cross_z": jnp.where(out, z, c["cross_z"])}

    @staticmethod
    def _boundary(c, hit_boundary, x, S: int):
        """At a robot-step boundary: record the ball position there and move to the next step."""
        oh = jax.nn.one_hot(c["k"], S, dtype=bool) & hit_boundary
        return c | {"rec": jnp.where(oh[:, None], x, c["rec"]), "k": c["k"] + hit_boundary.astype(jnp.int32)}

    def _window_begin(self, c):
        """One env's MuJoCo data at the start of its window (the ball's qpos and qvel from its carry)."""
        d = self._d0
        return d.replace(qpos=d.qpos.at[0:7].set(c["qpos"]), qvel=d.qvel.at[0:6].set(c["qvel"]))

    def _window_chunk(self, d, c, seg, S: int, dt_r: float, n_sub: int, n: int):
        """`n` substeps of one env, each cut at robot-step boundaries: an mjx.step of <= dt_r / n_sub
        while the ball is in contact or within the gate margin of a surface, else a free-flight step
        as `_free_flight_iter`'s (so a window carries a ball through its contact and on). `fine`
        in the carry: the last substep needed MuJoCo's step (a window ends once no env does). A first
        contact with a `stop_surfaces` surface ends the env's policy step there (`stop_k`)."""
        p = self.params
        h_fine = dt_r / n_sub
        sim = self.sim
        ball_body = sim._ball_body
        steps = jnp.arange(S)

        def substep(carry, _):
            d, c = carry
            live = c["k"] < S
            kk = jnp.minimum(c["k"], S - 1)
            left = dt_r - c["tau"]
            pos_a, quat_a, pv, wl = _paddle_at(seg, S, kk, c["tau"])
            x0, v = d.qpos[0:3], d.qvel[0:3]
            quat0, wloc = d.qpos[3:7], d.qvel[3:6]
            w = rotation.quat_to_mat(quat0) @ wloc
            gap, h_safe = self._gap_step(x0, v, w, pos_a, quat_a, pv, jnp.linalg.norm(wl))
            fine = (gap <= p.gate_margin_m) | jnp.any(c["in_contact"])
            h_mjx = jnp.minimum(h_fine, left)
            h_free = jnp.minimum(h_safe, left)
            h = jnp.where(fine, h_mjx, h_free)
            reached = jnp.where(fine, h_fine >= left * (1 - 1e-6), h_safe >= left)
            # Near a surface: MuJoCo's step.
            d1 = sim._set_paddle(d, pos_a, quat_a, pv, wl)
            d1 = d1.replace(xfrc_applied=d1.xfrc_applied.at[ball_body, 0:3].set(bm.air_force(p, v, w)))
            model = self.model.replace(opt=self.model.opt.replace(timestep=h_mjx))
            d1 = sim.mjx_step(model, d1)
            # Clear of every surface: free flight (both are computed under vmap; the mode selects).
            xf, vf, qf = self._flight(x0, v, quat0, wloc, w, h_free)
            df = d.replace(qpos=d.qpos.at[0:3].set(xf).at[3:7].set(qf), qvel=d.qvel.at[0:3].set(vf))
            d1 = jax.tree_util.tree_map(lambda a, b: jnp.where(fine, a, b), d1, df)
            on = sim._contacts(d1) & fine
            onset = live & on & ~c["in_contact"]
            x1 = d1.qpos[0:3]
            pos_b, quat_b, _, _ = _paddle_at(seg, S, kk, c["tau"] + h)
            through = live & bm.passes_through_blade(p, x0, x1, pos_a, quat_a, pos_b, quat_b)
            first_tb = onset[0] & ~c["bounce"]
            c = self._cross(c, x0, x1, live)
            c = c | {
                "hit": c["hit"] | onset[1], "bounce": c["bounce"] | onset[0],
                "bounce_pos": jnp.where(first_tb, x0, c["bounce_pos"]),
                "n_bounces": c["n_bounces"] + onset[0].astype(jnp.int32),
                "net_hit": c["net_hit"] | onset[2], "net_on": c["net_on"] | (live & on[2]),
                "floor_hit": c["floor_hit"] | onset[3], "n_through": c["n_through"] + through.astype(jnp.int32),
                "in_contact": jnp.where(live, on, c["in_contact"]),
                "tau": jnp.where(live, jnp.where(reached, 0.0, c["tau"] + h), c["tau"]),
                "fine": live & fine, "fine_substeps": c["fine_substeps"] + (live & fine).astype(jnp.int32)}
            c = self._boundary(c, live & reached, x1, S)
            # A ball's first touch of a stop surface ends its step: held there for the step's rest.
            stop = live & jnp.any(onset & self._stop_mask)
            c = c | {"rec": jnp.where((stop & (steps >= kk))[:, None], x1, c["rec"]),
                     "k": jnp.where(stop, S, c["k"]), "stop_k": jnp.where(stop, kk, c["stop_k"])}
            d = jax.tree_util.tree_map(lambda a, b: jnp.where(live, a, b), d1, d)
            return (d, c), None

        (d, c), _ = jax.lax.scan(substep, (d, c), None, length=n, unroll=bool(p.chunk_unrolled))
        return d, c

    @staticmethod
    def _window_end(d, c):
        return c | {"qpos": d.qpos[0:7], "qvel": d.qvel[0:6]}

    # ----------------------------------------------------------- the policy step
    def _carry0(self, st: GatedState, active, S: int):
        f, z = jnp.zeros((), bool), jnp.zeros((), jnp.int32)
        return {"qpos": st.qpos, "qvel": st.qvel, "in_contact": st.in_contact, "k": jnp.where(active, 0, S).astype(jnp.int32),
                "tau": jnp.zeros((), jnp.float32), "queued": f, "ff_iters": z, "windows": z,
                "rec": jnp.broadcast_to(st.qpos[:3], (S, 3)), "hit": f, "bounce": f, "bounce_pos": jnp.zeros(3, jnp.float32),
                "n_bounces": z, "net_hit": f, "net_on": f, "floor_hit": f, "n_through": z, "any_cross": f,
                "cross_out": f, "cross_z": jnp.zeros((), jnp.float32), "unresolved": f, "fine": f,
                "fine_substeps": z, "stop_k": jnp.asarray(S, jnp.int32)}

    def _batched(self, st, pos, rot, active, S: int, dt_r: float):
        """advance() over a leading batch axis B (the custom batching rule's body)."""
        p = self.params
        B = active.shape[0]
        cap = int(min(B, max(p.window_capacity_min, math.ceil(p.window_capacity_fraction * B))))
        n_sub = max(1, int(math.ceil(dt_r / p.dt_s - 1e-9)))
        chunk = max(1, int(p.window_chunk_substeps))
        n_chunks = max(1, int(math.ceil(p.window_s / (dt_r / n_sub) / chunk - 1e-9)))
        seg = jax.vmap(lambda a, b: _segments(a, b, dt_r))(pos, rot)
        c = jax.vmap(lambda s, a: self._carry0(s, a, S))(st, active)
        ff = jax.vmap(lambda cc, sg: self._free_flight_iter(cc, sg, S, dt_r))
        begin = jax.vmap(self._window_begin)
        step_chunk = jax.vmap(lambda d, cc, sg: self._window_chunk(d, cc, sg, S, dt_r, n_sub, chunk))
        end = jax.vmap(self._window_end)
        max_rounds = p.max_windows * int(math.ceil(B / cap)) + 2 * p.max_windows + 2

        def window(sub, sub_seg):
            """Chunks of substeps while any env of the window still needs MuJoCo's step (in contact
            or within the margin) and has time left in the step, up to window_s."""
            def cond(carry):
                _, cc, i = carry
                return (i == 0) | ((i < n_chunks) & jnp.any((cc["k"] < S) & cc["fine"]))

            def body(carry):
                d, cc, i = carry
                d, cc = step_chunk(d, cc, sub_seg)
                return d, cc, i + 1

            d, sub, i = jax.lax.while_loop(cond, body, (begin(sub), sub, 0))
            return end(d, sub), i * chunk

        def ff_cond(c):
            return jnp.any((c["k"] < S) & ~c["queued"]) & (jnp.max(c["ff_iters"]) < p.free_flight_iterations)

        def round_body(carry):
            c, r, rw, n_seq = carry
            c = c | {"queued": jnp.zeros_like(c["queued"]), "ff_iters": jnp.zeros_like(c["ff_iters"])}
            c = jax.lax.while_loop(ff_cond, lambda cc: ff(cc, seg), c)
            # Only balls at a surface go to a window; free flight that ran out of iterations goes on
            # in the next round (a window would step it in free flight too, at 8 mjx.steps a chunk).
            queued = (c["k"] < S) & c["queued"]
            want = queued & (c["windows"] < p.max_windows)
            over = queued & ~want
            c = c | {"unresolved": c["unresolved"] | over, "k": jnp.where(over, S, c["k"])}
            idx = jnp.nonzero(want, size=cap, fill_value=B)[0]

            def run(c):
                take = lambda a: a.at[idx].get(mode="fill", fill_value=0)  # noqa: E731
                sub = jax.tree_util.tree_map(take, c)
                sub = sub | {"k": jnp.where(idx < B, sub["k"], S)}
                out, n = window(sub, jax.tree_util.tree_map(take, seg))
                out = out | {"windows": out["windows"] + 1}
                return jax.tree_util.tree_map(lambda a, b: a.at[idx].set(b, mode="drop"), c, out), n

            c, n = jax.lax.cond(jnp.any(want), run, lambda c: (c, 0), c)
            return c, r + 1, rw + (n > 0).astype(jnp.int32), n_seq + n

        c, _, rounds, n_seq = jax.lax.while_loop(lambda cr: jnp.any(cr[0]["k"] < S) & (cr[1] < max_rounds), round_body,
                                                 (c, 0, 0, 0))
        left = c["k"] < S                       # out of rounds: counted as unresolved, never trained on
        c = c | {"unresolved": c["unresolved"] | left, "k": jnp.where(left, S, c["k"])}
        new, ev, rec = jax.vmap(self._finish)(st, c)
        # The batch's rounds of windows and its window substeps in sequence this policy step (the
        # sequential cost: each is an mjx.step of the window's compact batch), the same in every env.
        per_batch = lambda x: jnp.broadcast_to(jnp.asarray(x, jnp.int32), (B,))  # noqa: E731
        return new, ev | {"rounds": per_batch(rounds), "sequential_substeps": per_batch(n_seq)}, rec

    def _finish(self, st: GatedState, c):
        """One env's state, events and recorded positions from its carry (`rounds` is added per batch)."""
        finite = jnp.all(jnp.isfinite(c["qpos"])) & jnp.all(jnp.isfinite(c["qvel"]))
        cross = c["any_cross"] & ~c["net_on"]
        out = c["cross_out"] & ~c["net_on"]
        ev = {"paddle_hit": c["hit"], "table_bounce": c["bounce"], "table_bounce_pos": c["bounce_pos"],
              "n_table_bounces": c["n_bounces"], "net_hit": c["net_hit"], "net_cross": cross, "cross_out": out,
              "net_cross_height_m": jnp.where(out, c["cross_z"] - self.params.net_height_m, 0.0),
              "floor_hit": c["floor_hit"], "pass_through": c["n_through"] > 0, "nonfinite": ~finite,
              "unresolved": c["unresolved"], "windows": c["windows"], "fine_substeps": c["fine_substeps"],
              "stopped_step": c["stop_k"]}
        new = GatedState(qpos=c["qpos"], qvel=c["qvel"], in_contact=c["in_contact"],
                         n_pass_throughs=st.n_pass_throughs + c["n_through"])
        return new, ev, c["rec"]

    def _make_advance(self):
        cache = {}

        def get(S, dt_r):
            key = (S, dt_r)
            if key in cache:
                return cache[key]

            @custom_batching.custom_vmap
            def adv(st, pos, rot, active):
                one = jax.tree_util.tree_map(lambda a: a[None], (st, pos, rot, active))
                return jax.tree_util.tree_map(lambda a: a[0], self._batched(*one, S, dt_r))

            @adv.def_vmap
            def rule(axis_size, in_batched, st, pos, rot, active):
                args = [jax.tree_util.tree_map(
                    lambda a, b: a if b else jnp.broadcast_to(a, (axis_size,) + jnp.shape(a)), x, bt)
                    for x, bt in zip((st, pos, rot, active), in_batched)]
                out = self._batched(*args, S, dt_r)
                return out, jax.tree_util.tree_map(lambda _: True, out)

            cache[key] = adv
            return adv

        return get

    def advance(self, st: GatedState, pos, rot, dt_r: float, active=True):
        """One policy step: the paddle's path `pos` (S+1, 3) m, `rot` (S+1, 3, 3) at the robot-step
        boundaries (dt_r s apart, a Python float). `active` False leaves the ball as it is (a finished
        episode). Returns (state, events dict (ball_backend.EVENT_NAMES + cross_out, unresolved), ball
        positions (S, 3) m at the ends of the robot steps)."""
        S = int(pos.shape[0]) - 1
        f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
        return self._advance(S, float(dt_r))(st, f(pos), f(rot), jnp.asarray(active, bool))
