"""The cell's ball behind one interface: the MuJoCo ball (ttjax.cell.ball_mjx, contacts by MuJoCo;
by default stepped finely only near a surface, ttjax.cell.ball_gated) or the analytic ball
(ttjax.ball with a model of the cell file's choosing).

All: `init(pos, vel, spin, paddle_pos, paddle_rot) -> st`, `ball(st) -> (pos, vel, spin)` and
`advance(st, pos, rot, dt_r, active) -> (st, events dict, ball positions (S, 3) m)`: one policy
step of S robot steps of dt_r s, the paddle along the path `pos` (S+1, 3), `rot` (S+1, 3, 3) (each
robot step at constant linear and body-frame angular velocity); `active` False leaves the ball as it
was. Events of the policy step (scalars unless noted): paddle_hit, table_bounce, table_bounce_pos (3,)
(the first onset), n_table_bounces, net_hit, net_cross, cross_out (a crossing toward the opponent),
net_cross_height_m (of that crossing), floor_hit, pass_through, nonfinite, unresolved (a ball the
gated stepper could not carry through the step: a fault), windows (fine-stepping windows the gated
stepper ran for this env; 0 for the others), rounds and sequential_substeps (the rounds of windows
its batch needed and their mjx.steps in sequence: the sequential cost; 0 for the others),
stopped_step (the robot step in which a stop-surface contact ended the ball's step, its later
positions held: not camera frames; S if none, always S for the others).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from envs.rally import vee_over_dt
from ttjax import ball as tball
from ttjax.errors import InputError

EVENT_NAMES = ("paddle_hit", "table_bounce", "table_bounce_pos", "n_table_bounces", "net_hit", "net_cross",
               "net_cross_height_m", "floor_hit", "pass_through", "nonfinite")


analytic_model = tball.model_from_spec   # 'isr', 'gao' or a ball-model JSON path


def advance_by_steps(ball, st, pos, rot, dt_r: float, active=True):
    """`advance` through a ball's per-robot-step `step(st, pos0, rot0, pos1, rot1, dt_r) -> (st, events)`
    (the analytic ball, and the MuJoCo ball stepped at dt_s throughout): a lax.scan over the S steps,
    its events gathered over them."""
    S = pos.shape[0] - 1

    def body(carry, j):
        s, ev = carry
        s2, e = ball.step(s, pos[j], rot[j], pos[j + 1], rot[j + 1], dt_r)
        bpos, bvel, _ = ball.ball(s2)
        out = e["net_cross"] & (bvel[1] > 0)
        first = e["table_bounce"] & ~ev["table_bounce"]
        ev = {k: ev[k] | e[k] for k in ("paddle_hit", "table_bounce", "net_hit", "net_cross", "floor_hit",
                                        "pass_through", "nonfinite")} | {
            "table_bounce_pos": jnp.where(first, e["table_bounce_pos"], ev["table_bounce_pos"]),
            "n_table_bounces": ev["n_table_bounces"] + jnp.asarray(e["n_table_bounces"], jnp.int32),
            "cross_out": ev["cross_out"] | out,
            "net_cross_height_m": jnp.where(out, e["net_cross_height_m"], ev["net_cross_height_m"]),
            "unresolved": ev["unresolved"], "windows": ev["windows"], "rounds": ev["rounds"],
            "sequential_substeps": ev["sequential_substeps"], "stopped_step": ev["stopped_step"]}
        return (s2, ev), bpos

    f = jnp.zeros((), bool)
    ev0 = {k: f for k in ("paddle_hit", "table_bounce", "net_hit", "net_cross", "floor_hit", "pass_through",
                          "nonfinite", "cross_out", "unresolved")} | {
        "table_bounce_pos": jnp.zeros(3, jnp.float32), "n_table_bounces": jnp.zeros((), jnp.int32),
        "net_cross_height_m": jnp.zeros((), jnp.float32), "windows": jnp.zeros((), jnp.int32), "rounds": jnp.zeros((), jnp.int32),
        "sequential_substeps": jnp.zeros((), jnp.int32), "stopped_step": jnp.asarray(S, jnp.int32)}
    (st2, ev), bpos = jax.lax.scan(body, (st, ev0), jnp.arange(S))
    active = jnp.asarray(active, bool)
    st2 = jax.tree_util.tree_map(lambda a, b: jnp.where(active, a, b), st2, st)
    ev = jax.tree_util.tree_map(lambda a: jnp.where(active, a, jnp.zeros_like(a)), ev) | {"stopped_step": ev["stopped_step"]}
    bpos = jnp.where(active, bpos, ball.ball(st)[0])
    return st2, ev, bpos


class AnalyticBall:
    """ttjax.ball (impacts at their time of contact) with the paddle's motion held over a step."""

    kind = "analytic"

    def __init__(self, spec: str = "gao"):
        self.model, self.params = analytic_model(spec)
        r, h = tball.paddle_dimensions()
        self.paddle_radius_m = jnp.float32(r)
        self.paddle_half_thickness_m = jnp.float32(h)

    def init(self, pos, vel, spin, paddle_pos=None, paddle_rot=None):
        return tball.BallState(pos=jnp.asarray(pos, jnp.float32), vel=jnp.asarray(vel, jnp.float32),
                               spin=jnp.asarray(spin, jnp.float32))

    def step(self, st, pos0, rot0, pos1, rot1, duration_s: float):
        paddle = tball.Paddle(pos=pos0, rot=rot0, vel=(pos1 - pos0) / duration_s,
                              ang_vel=vee_over_dt(rot0, rot1, duration_s), radius_m=self.paddle_radius_m,
                              half_thickness_m=self.paddle_half_thickness_m)
        st2, e = tball.step(self.model, self.params, st, duration_s, paddle)
        ev = {"paddle_hit": e.paddle_hit, "table_bounce": e.table_bounce, "table_bounce_pos": e.table_bounce_pos,
              "n_table_bounces": e.table_bounce.astype(jnp.int32), "net_hit": e.net_hit, "net_cross": e.net_cross,
              "net_cross_height_m": e.net_cross_height_m, "floor_hit": e.floor_hit,
              # Impacts at their time of contact: no pass-through by construction (the training env does not
              # count an unresolved contact as a fault either).
              "pass_through": jnp.zeros((), bool), "nonfinite": e.nonfinite}
        return st2, ev

    def advance(self, st, pos, rot, dt_r: float, active=True):
        return advance_by_steps(self, st, pos, rot, dt_r, active)

    @staticmethod
    def ball(st):
        return st.pos, st.vel, st.spin


def mjx_available() -> bool:
    import importlib.util

    return importlib.util.find_spec("ttjax.cell.ball_mjx") is not None


def mjx_params(overrides: dict, file: str | None = None):
    """MjxBallParams with the cell file's `ball.mjx` fields (validated; errors name ball.mjx.<field>)."""
    if not mjx_available():
        raise InputError("ball.model: mjx needs ttjax/cell/ball_mjx.py, which this checkout does not have "
                         "(use ball.model: analytic)", file=file, field="ball.model")
    from ttjax import config as cfgmod
    from ttjax.cell import ball_mjx

    params = cfgmod.from_dict(ball_mjx.MjxBallParams, cfgmod._Mapping(dict(overrides), getattr(overrides, "lines", {})),
                              file=file, prefix="ball.mjx.")
    if hasattr(ball_mjx, "validate"):
        ball_mjx.validate(params, file=file, prefix="ball.mjx.")
    return params


class MjxBallAdapter:
    """ttjax.cell.ball_mjx.MjxBall with its events as the dict above; `advance` through
    ttjax.cell.ball_gated unless the cell file sets ball.mjx.gated: false."""

    kind = "mjx"

    def __init__(self, overrides: dict, file: str | None = None):
        from ttjax.cell import ball_gated

        self.params = mjx_params(overrides, file)
        self.gated = ball_gated.GatedMjxBall(self.params) if self.params.gated else None
        self.sim = self.gated.sim if self.gated is not None else ball_gated.bm.MjxBall(self.params)

    def init(self, pos, vel, spin, paddle_pos, paddle_rot):
        if self.gated is not None:
            return self.gated.init(pos, vel, spin)
        return self.sim.init(pos, vel, spin, paddle_pos, paddle_rot)

    def advance(self, st, pos, rot, dt_r: float, active=True):
        if self.gated is not None:
            return self.gated.advance(st, pos, rot, dt_r, active)
        return advance_by_steps(self, st, pos, rot, dt_r, active)

    def step(self, st, pos0, rot0, pos1, rot1, duration_s: float):
        st2, e = self.sim.step(st, pos0, rot0, pos1, rot1, duration_s)
        ev = {name: getattr(e, name) for name in EVENT_NAMES}
        ev["n_table_bounces"] = jnp.asarray(ev["n_table_bounces"], jnp.int32)
        return st2, ev

    def ball(self, st):
        return (self.gated or self.sim).ball(st)


def make(ball_cfg, file: str | None = None):
    """The cell's ball of a CellBallConfig."""
    if ball_cfg.model == "analytic":
        return AnalyticBall(ball_cfg.analytic_model)
    return MjxBallAdapter(ball_cfg.mjx, file)
