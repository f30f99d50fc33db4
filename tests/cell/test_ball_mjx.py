"""The cell's MuJoCo-contact ball (ttjax.cell.ball_mjx): a table bounce and a paddle hit go the
right way with a plausible restitution and fire their events, drag slows and topspin dips the
ball, a ball too fast for the contact to stop passes through the blade and is counted, and it
all runs under vmap. One jitted rollout serves every default-tier test (compile once)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import constants as C
from ttjax.cell.ball_mjx import MjxBall, MjxBallParams, validate
from ttjax.errors import InputError

SLOW = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")

STEP_S = 0.002          # a robot physics step
N_STEPS = 20            # 40 ms
# A coarser ball step than the default (which is chosen for 1 % convergence: too many substeps for
# a fast test): these tests check directions, signs, events and rough sizes, not the last percent.
TEST_DT_S = 1e-4
FACE_OPP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])   # blade normal rot[:, 2] = +y (toward the opponent)
FAR = np.array([0.0, -3.0, 0.5])

# name: (ball pos, vel, spin, paddle pos at t=0, paddle vel)
CASES = {
    "table": ((0.2, -0.5, 0.06), (0.0, -2.0, -3.0), (0, 0, 0), FAR, (0, 0, 0)),
    "paddle": ((0.0, -0.9, 0.3), (0.0, -5.0, 0.0), (0, 0, 0), (0.0, -1.0, 0.3), (0.0, 3.0, 0.0)),
    "topspin": ((0.0, 0.1, 0.6), (0.0, -6.0, 0.0), (150.0, 0, 0), FAR, (0, 0, 0)),
    "nospin": ((0.0, 0.1, 0.6), (0.0, -6.0, 0.0), (0, 0, 0), FAR, (0, 0, 0)),
    # 150 m/s into the blade: the soft contact cannot stop it inside the blade's 25 mm (ball radius
    # plus half thickness), so the centre crosses the mid-plane: a pass-through to count.
    "through": ((0.0, -0.9, 0.3), (0.0, -150.0, 0.0), (0, 0, 0), (0.0, -1.0, 0.3), (0, 0, 0)),
}
NAMES = list(CASES)


@pytest.fixture(scope="module")
def rollout():
    ball = MjxBall(MjxBallParams(dt_s=TEST_DT_S))
    rot = jnp.asarray(FACE_OPP, jnp.float32)
    arr = lambda i: jnp.asarray(np.array([CASES[n][i] for n in NAMES], float), jnp.float32)  # noqa: E731

    def one(pos, vel, spin, pp0, pv):
        st = ball.init(pos, vel, spin, pp0, rot)

        def body(st, k):
            a, b = pp0 + pv * k * STEP_S, pp0 + pv * (k + 1) * STEP_S
            st, ev = ball.step(st, a, rot, b, rot, STEP_S)
            return st, (MjxBall.ball(st), st.in_contact, ev)
        return jax.lax.scan(body, st, jnp.arange(N_STEPS, dtype=jnp.float32))

    st, ((pos, vel, spin), on, ev) = jax.jit(jax.vmap(one))(arr(0), arr(1), arr(2), arr(3), arr(4))
    out = dict(pos=np.asarray(pos), vel=np.asarray(vel), spin=np.asarray(spin), on=np.asarray(on),
               ev=jax.tree_util.tree_map(np.asarray, ev), n_pt=np.asarray(st.n_pass_throughs))
    return lambda name: {k: (v[NAMES.index(name)] if k != "ev" else jax.tree_util.tree_map(lambda a: a[NAMES.index(name)], v))
                         for k, v in out.items()}


def _around(r, hit):
    """Velocities at the end of the step before the contact began (`hit`: the step events) and at the
    end of the first step after it that ends out of contact (a contact is ~1 ms: shorter than a step)."""
    first = int(np.argmax(hit))
    k = 0 if hit is r["ev"].table_bounce else 1
    after = first + int(np.argmax(~r["on"][first:, k]))
    return r["vel"][first - 1], r["vel"][after]


def test_table_bounce(rollout):
    r = rollout("table")
    ev = r["ev"]
    assert ev.n_table_bounces.sum() == 1 and ev.table_bounce.sum() == 1
    assert not ev.paddle_hit.any() and not ev.net_hit.any() and not ev.floor_hit.any() and not ev.nonfinite.any()
    v_in, v_out = _around(r, ev.table_bounce)
    e = -v_out[2] / v_in[2]
    assert 0.8 < e < 0.97, e                    # REFERENCE.md: e 0.85-0.97 across sources
    assert v_out[1] < 0 and abs(v_out[0]) < 1e-3  # keeps going toward the robot, no sideways kick
    assert v_out[1] > v_in[1]                   # friction takes some of the forward speed
    assert r["spin"][-1][0] > 5.0               # and turns it into topspin (+x for a ball going -y)
    i = int(np.argmax(ev.table_bounce))
    bp = ev.table_bounce_pos[i]
    assert abs(bp[2] - C.BALL_RADIUS_M) < 3e-3 and abs(bp[0] - 0.2) < 1e-3 and -0.8 < bp[1] < -0.5


def test_paddle_hit(rollout):
    r = rollout("paddle")
    ev = r["ev"]
    assert ev.paddle_hit.sum() == 1 and not ev.pass_through.any() and r["n_pt"] == 0
    assert not ev.table_bounce.any()
    v_in, v_out = _around(r, ev.paddle_hit)
    v_pad = np.array([0, 3.0, 0])
    e = -(v_out - v_pad)[1] / (v_in - v_pad)[1]
    assert v_out[1] > 5.0                       # returned toward the opponent, faster than the paddle
    assert 0.6 < e < 0.95, e                    # rubber 0.69-0.77 (Gossard), Gao's racket 0.9
    assert abs(v_out[0]) < 1e-2


def test_drag_slows_and_topspin_dips(rollout):
    top, flat = rollout("topspin"), rollout("nospin")
    for r in (top, flat):
        assert not r["ev"].table_bounce.any() and not r["ev"].net_hit.any()
    t = N_STEPS * STEP_S
    assert -6.0 < flat["vel"][-1][1] < -5.0     # drag: |v| falls (Kd 0.12 1/m: about 0.25 m/s in 60 ms)
    drop_flat = 0.6 - flat["pos"][-1][2]
    assert abs(drop_flat - 0.5 * C.GRAVITY_MPS2 * t ** 2) < 2e-3
    extra = flat["pos"][-1][2] - top["pos"][-1][2]
    p = MjxBallParams()
    want = 0.5 * p.magnus_km * 150.0 * 6.0 * t ** 2    # w x v = (150, 0, 0) x (0, -6, 0) = (0, 0, -900)
    assert 0.7 * want < extra < 1.3 * want, (extra, want)
    assert abs(top["pos"][-1][0]) < 1e-4


def test_pass_through_is_counted(rollout):
    r = rollout("through")
    ev = r["ev"]
    assert ev.pass_through.sum() >= 1 and ev.n_pass_throughs.sum() == r["n_pt"] >= 1
    assert r["vel"][-1][1] < 0                  # it went through the blade, not back


def test_net_cross_reported(rollout):
    r = rollout("nospin")
    ev = r["ev"]
    assert ev.net_cross.sum() == 1 and not ev.net_hit.any()
    h = ev.net_cross_height_m[int(np.argmax(ev.net_cross))]
    assert abs(h - (0.6 - 0.5 * C.GRAVITY_MPS2 * (0.1 / 6.0) ** 2 - C.NET_HEIGHT_M)) < 2e-3


def test_bad_params_name_the_field():
    with pytest.raises(InputError, match="dt_s"):
        validate(MjxBallParams(dt_s=0.0))
    with pytest.raises(InputError, match="ball.mjx.table_friction"):
        validate(MjxBallParams(table_friction=(-1.0, 0.0, 0.0)), file="cell.yaml", prefix="ball.mjx.")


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
