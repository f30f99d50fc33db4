"""The cell's ball behind one interface: the MuJoCo ball (ttjax.cell.ball_mjx, contacts by MuJoCo)
or the analytic ball (ttjax.ball with a model of the cell file's choosing).

Both: `init(pos, vel, spin, paddle_pos, paddle_rot) -> st`, `step(st, pos0, rot0, pos1, rot1,
duration_s) -> (st, events dict)`, `ball(st) -> (pos, vel, spin)`; the paddle moves from pose 0 to
pose 1 over the step. Events (scalars unless noted): paddle_hit, table_bounce, table_bounce_pos (3,),
n_table_bounces, net_hit, net_cross, net_cross_height_m, floor_hit, pass_through, nonfinite.
"""

from __future__ import annotations

import jax.numpy as jnp

from envs.rally import vee_over_dt
from ttjax import ball as tball
from ttjax.errors import InputError

EVENT_NAMES = ("paddle_hit", "table_bounce", "table_bounce_pos", "n_table_bounces", "net_hit", "net_cross",
               "net_cross_height_m", "floor_hit", "pass_through", "nonfinite")


analytic_model = tball.model_from_spec   # 'isr', 'gao' or a ball-model JSON path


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
    """ttjax.cell.ball_mjx.MjxBall with its events as the dict above."""

    kind = "mjx"

    def __init__(self, overrides: dict, file: str | None = None):
        from ttjax.cell import ball_mjx

        self.params = mjx_params(overrides, file)
        self.sim = ball_mjx.MjxBall(self.params)

    def init(self, pos, vel, spin, paddle_pos, paddle_rot):
        return self.sim.init(pos, vel, spin, paddle_pos, paddle_rot)

    def step(self, st, pos0, rot0, pos1, rot1, duration_s: float):
        st2, e = self.sim.step(st, pos0, rot0, pos1, rot1, duration_s)
        ev = {name: getattr(e, name) for name in EVENT_NAMES}
        ev["n_table_bounces"] = jnp.asarray(ev["n_table_bounces"], jnp.int32)
        return st2, ev

    def ball(self, st):
        return self.sim.ball(st)


def make(ball_cfg, file: str | None = None):
    """The cell's ball of a CellBallConfig."""
    if ball_cfg.model == "analytic":
        return AnalyticBall(ball_cfg.analytic_model)
    return MjxBallAdapter(ball_cfg.mjx, file)
