"""The cell's MuJoCo-contact ball (ttjax.cell.ball_mjx): bad parameters name their field; in the long
tier, a ball far too fast for the substep passes through the blade and is counted, and the unrolled
line search solves as mjx's loop does. Its physics (a table bounce and a paddle hit with plausible
restitution, drag, the Magnus dip, a net crossing, a pass-through) is tested in
tests/cell/test_ball_gated.py, on the MjxBall.step rollout that the gated ball is compared with (one
compile for both)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mujoco import mjx

from ttjax.cell.ball_mjx import MjxBall, MjxBallParams, validate
from ttjax.errors import InputError

SLOW = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")

FACE_OPP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])   # blade normal rot[:, 2] = +y (toward the opponent)


def test_bad_params_name_the_field():
    with pytest.raises(InputError, match="dt_s"):
        validate(MjxBallParams(dt_s=0.0))
    with pytest.raises(InputError, match="ball.mjx.table_friction"):
        validate(MjxBallParams(table_friction=(-1.0, 0.0, 0.0)), file="cell.yaml", prefix="ball.mjx.")
    with pytest.raises(InputError, match="ball.mjx.ls_unrolled"):
        validate(MjxBallParams(ls_unrolled="yes"), file="cell.yaml", prefix="ball.mjx.")


@SLOW
def test_the_unrolled_line_search_is_the_same_arithmetic():
    """ls_unrolled changes the code XLA gets (no while loop), not the solve: 40 substeps of a ball
    pressed into the table with spin agree to float rounding."""
    outs = []
    for on in (False, True):
        ball = MjxBall(MjxBallParams(ls_unrolled=on))
        d = mjx.make_data(ball.model)
        d = d.replace(qpos=d.qpos.at[0:7].set(jnp.asarray([0.1, 0.5, 0.0195, 1.0, 0, 0, 0])),
                      qvel=d.qvel.at[0:6].set(jnp.asarray([0.5, 3.0, -4.0, 50.0, -80.0, 10.0])))
        model = ball.model.replace(opt=ball.model.opt.replace(timestep=1.25e-5))
        r = jax.jit(lambda x: jax.lax.fori_loop(0, 40, lambda i, y: ball.mjx_step(model, y), x))(d)
        outs.append(np.asarray(r.qvel[0:6]))
    assert outs[0][2] > 0.5                      # the ball has left the table upward
    np.testing.assert_allclose(outs[1], outs[0], rtol=0, atol=1e-5)


@SLOW
def test_huge_dt_passes_through_and_is_counted():
    ball = MjxBall(MjxBallParams(dt_s=2e-3))
    rot = jnp.asarray(FACE_OPP, jnp.float32)
    pp = jnp.asarray([0.0, -1.0, 0.3])
    # 30 mm in front of the blade's mid-plane (no contact yet) and 20 mm behind it one 2 ms substep later.
    st = ball.init(jnp.asarray([0.0, -0.97, 0.3]), jnp.asarray([0.0, -25.0, 0.0]), jnp.zeros(3), pp, rot)
    step = jax.jit(lambda s: ball.step(s, pp, rot, pp, rot, 0.002))
    n = 0
    for _ in range(4):
        st, ev = step(st)
        n += int(ev.n_pass_throughs)
    assert n >= 1 and int(st.n_pass_throughs) == n
