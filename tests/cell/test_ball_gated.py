"""Contact-gated stepping of the cell's ball (ttjax.cell.ball_gated) against MjxBall.step at the
same dt throughout: the same bounces, hits and events; free flight agrees closely; a pass-through
is still counted; a ball resting on the table is reported unresolved, not stepped forever; an
inactive env is left as it was; a floor touch ends the step where it began. The gated ball runs with a window capacity of one env, so the
queued envs go through in several rounds (the chunking is what the fine-stepping match checks). A coarser dt (25 us) than the default for speed: this checks the
stepping's bookkeeping, the 12.5 us convergence is experiments/bench/cell_ball_gated.py's.
The MuJoCo ball's own physics (a table bounce and a paddle hit with plausible restitution, drag,
the Magnus dip, a net crossing, a pass-through) is checked on the same MjxBall.step rollout at the
end: one compile for both (tests/cell/test_ball_mjx.py keeps the parameter checks)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import constants as C
from ttjax.cell.ball_gated import GatedMjxBall
from ttjax.cell.ball_mjx import MjxBall, MjxBallParams

STEP_S = 0.002           # robot step
S = 10                   # robot steps per advance (20 ms)
N_ADV = 2                # advances (40 ms)
DT_S = 2.5e-5
FACE_OPP = np.array([[1.0, 0, 0], [0, 0, 1.0], [0, -1.0, 0]])
FAR = (0.0, -3.0, 0.5)

# name: (ball pos, vel, spin, paddle pos at t=0, paddle vel)
CASES = {
    "table": ((0.2, -0.5, 0.06), (0.0, -2.0, -3.0), (40.0, 0, 0), FAR, (0, 0, 0)),
    "paddle": ((0.0, -0.9, 0.3), (0.0, -5.0, 0.0), (0, 0, 0), (0.0, -1.0, 0.3), (0.0, 3.0, 0.0)),
    "flight": ((0.0, 0.1, 0.6), (0.5, -6.0, 1.0), (150.0, 0, 30.0), FAR, (0, 0, 0)),
    "through": ((0.0, -0.9, 0.3), (0.0, -150.0, 0.0), (0, 0, 0), (0.0, -1.0, 0.3), (0, 0, 0)),
    "resting": ((0.3, 0.4, 0.02), (0.0, 0.0, 0.0), (0, 0, 0), FAR, (0, 0, 0)),
    "inactive": ((0.0, 0.1, 0.6), (0.5, -6.0, 1.0), (150.0, 0, 30.0), FAR, (0, 0, 0)),
    "floor": ((0.0, -2.0, C.FLOOR_Z_M + C.BALL_RADIUS_M + 0.01), (0.0, -1.0, -2.0), (0, 0, 0), FAR, (0, 0, 0)),
    # the MuJoCo ball's own physics (MjxBall.step, the `fine` fixture; tests at the end)
    "table0": ((0.2, -0.5, 0.06), (0.0, -2.0, -3.0), (0, 0, 0), FAR, (0, 0, 0)),
    "topspin": ((0.0, 0.1, 0.6), (0.0, -6.0, 0.0), (150.0, 0, 0), FAR, (0, 0, 0)),
    "nospin": ((0.0, 0.1, 0.6), (0.0, -6.0, 0.0), (0, 0, 0), FAR, (0, 0, 0)),
}
NAMES = list(CASES)


def _arr(i):
    return jnp.asarray(np.array([CASES[n][i] for n in NAMES], float), jnp.float32)


def _paths():
    """(N, N_ADV, S+1, 3) paddle positions and rotations of each case."""
    t = np.arange(N_ADV * S + 1) * STEP_S
    pos = np.array([[np.asarray(CASES[n][3]) + np.asarray(CASES[n][4]) * tt for tt in t] for n in NAMES])
    seg = np.stack([pos[:, k * S:(k + 1) * S + 1] for k in range(N_ADV)], 1)
    rot = np.broadcast_to(FACE_OPP, seg.shape[:3] + (3, 3))
    return jnp.asarray(seg, jnp.float32), jnp.asarray(rot, jnp.float32)


def _gated(params, active=None):
    ball = GatedMjxBall(params)
    pp, pr = _paths()
    act = jnp.ones(len(NAMES), bool) if active is None else jnp.asarray(active)

    def one(pos, vel, spin, pp, pr, a):
        st = ball.init(pos, vel, spin)

        def body(st, k):
            st, ev, bpos = ball.advance(st, pp[k], pr[k], STEP_S, a)
            return st, (GatedMjxBall.ball(st), ev, bpos)
        return jax.lax.scan(body, st, jnp.arange(N_ADV))

    st, ((p, v, w), ev, bpos) = jax.jit(jax.vmap(one))(_arr(0), _arr(1), _arr(2), pp, pr, act)
    return dict(pos=np.asarray(p), vel=np.asarray(v), spin=np.asarray(w), bpos=np.asarray(bpos),
                ev={k: np.asarray(x) for k, x in ev.items()}, n_pt=np.asarray(st.n_pass_throughs)), ball


@pytest.fixture(scope="module")
def gated():
    """One env per round of windows, at most two windows per env and policy step; "inactive" inactive."""
    p = MjxBallParams(dt_s=DT_S, window_capacity_fraction=1e-3, window_capacity_min=1, max_windows=2)
    return _gated(p, [n != "inactive" for n in NAMES])[0]


@pytest.fixture(scope="module")
def fine():
    ball = MjxBall(MjxBallParams(dt_s=DT_S))
    pp, pr = _paths()
    pp = jnp.concatenate([pp[:, 0, :-1], pp[:, 1]], 1)          # (N, N_ADV*S+1, 3)
    pr = jnp.concatenate([pr[:, 0, :-1], pr[:, 1]], 1)

    def one(pos, vel, spin, pp, pr):
        st = ball.init(pos, vel, spin, pp[0], pr[0])

        def body(st, k):
            st, ev = ball.step(st, pp[k], pr[k], pp[k + 1], pr[k + 1], STEP_S)
            return st, (MjxBall.ball(st), st.in_contact, ev)
        return jax.lax.scan(body, st, jnp.arange(N_ADV * S))

    st, ((p, v, w), on, ev) = jax.jit(jax.vmap(one))(_arr(0), _arr(1), _arr(2), pp, pr)
    return dict(pos=np.asarray(p), vel=np.asarray(v), spin=np.asarray(w), on=np.asarray(on),
                ev=jax.tree_util.tree_map(np.asarray, ev), n_pt=np.asarray(st.n_pass_throughs))


def test_gated_matches_fine_stepping(gated, fine):
    i = {n: NAMES.index(n) for n in NAMES}
    for n in ("table", "paddle", "flight"):
        v_g, v_f = gated["vel"][i[n], -1], fine["vel"][i[n], -1]
        tol = 2e-4 if n == "flight" else 0.015
        assert np.linalg.norm(v_g - v_f) <= tol * np.linalg.norm(v_f), (n, v_g, v_f)
        w_g, w_f = gated["spin"][i[n], -1], fine["spin"][i[n], -1]
        assert np.linalg.norm(w_g - w_f) <= max(tol * np.linalg.norm(w_f), 0.5), (n, w_g, w_f)
    # Robot-step positions (what the observation line and the recorders see) agree too.
    p_f = fine["pos"][i["flight"]].reshape(N_ADV, S, 3)
    assert np.abs(gated["bpos"][i["flight"]] - p_f).max() < 1e-4
    # The same events: one table bounce, one paddle hit (which really turned the ball).
    ev_g, ev_f = gated["ev"], fine["ev"]
    assert ev_g["n_table_bounces"][i["table"]].sum() == ev_f.n_table_bounces[i["table"]].sum() == 1
    assert ev_g["paddle_hit"][i["paddle"]].any() and ev_f.paddle_hit[i["paddle"]].any()
    assert gated["vel"][i["paddle"], -1, 1] > 0 and gated["vel"][i["table"], -1, 2] > 0
    assert not ev_g["paddle_hit"][i["flight"]].any() and not ev_g["table_bounce"][i["flight"]].any()
    # The flight crosses the net line toward the robot (no net contact): a crossing, not outward.
    assert ev_g["net_cross"][i["flight"]].any() and not ev_g["cross_out"][i["flight"]].any()


def test_pass_through_counted(gated, fine):
    k = NAMES.index("through")
    assert gated["n_pt"][k] >= 1 and fine["n_pt"][k] >= 1
    assert gated["ev"]["pass_through"][k].any()


def test_resting_ball_unresolved_not_stepped_forever(gated):
    k = NAMES.index("resting")
    assert gated["ev"]["unresolved"][k].any()
    others = [NAMES.index(n) for n in ("table", "paddle", "through", "flight")]
    assert not gated["ev"]["unresolved"][others].any()


def test_inactive_env_left_as_it_was(gated):
    k = NAMES.index("inactive")
    np.testing.assert_array_equal(gated["vel"][k], np.broadcast_to(np.asarray(CASES["inactive"][1], np.float32), (N_ADV, 3)))
    assert not any(gated["ev"][e][k].any() for e in ("paddle_hit", "table_bounce", "net_cross", "unresolved"))


def test_floor_touch_ends_the_step_where_it_began(gated):
    """A stop surface (the floor, by default): the touch is an event, the ball is held at its onset
    for the rest of the step (no MuJoCo contact is resolved), the step's later positions too."""
    k = NAMES.index("floor")
    ev = gated["ev"]
    assert ev["floor_hit"][k, 0] and ev["stopped_step"][k, 0] < S
    j = int(ev["stopped_step"][k, 0])
    np.testing.assert_array_equal(gated["bpos"][k, 0, j:], np.broadcast_to(gated["pos"][k, 0], (S - j, 3)))
    assert abs(gated["pos"][k, 0, 2] - (C.FLOOR_Z_M + C.BALL_RADIUS_M)) < 1e-3
    # The others ran to the step's end; the windows' substeps in sequence were counted.
    others = [NAMES.index(n) for n in ("table", "paddle", "flight")]
    assert (ev["stopped_step"][others] == S).all()
    assert (ev["sequential_substeps"][:, 0] > 0).all() and (ev["fine_substeps"][NAMES.index("flight")] == 0).all()


# ---------------------------------------------------------------- the MuJoCo ball's own physics
# (MjxBall.step at 25 us, the `fine` fixture: the same compile serves the comparison above)
def _case(fine, name):
    k = NAMES.index(name)
    return {"pos": fine["pos"][k], "vel": fine["vel"][k], "spin": fine["spin"][k], "on": fine["on"][k],
            "ev": jax.tree_util.tree_map(lambda a: a[k], fine["ev"]), "n_pt": fine["n_pt"][k]}


def _around(r, hit):
    """Velocities at the end of the step before the contact began (`hit`: the step events) and at the
    end of the first step after it that ends out of contact (a contact is ~1 ms: shorter than a step)."""
    first = int(np.argmax(hit))
    k = 0 if hit is r["ev"].table_bounce else 1
    after = first + int(np.argmax(~r["on"][first:, k]))
    return r["vel"][first - 1], r["vel"][after]


def test_mujoco_table_bounce(fine):
    r = _case(fine, "table0")
    ev = r["ev"]
    assert ev.n_table_bounces.sum() == 1 and ev.table_bounce.sum() == 1
    assert not ev.paddle_hit.any() and not ev.net_hit.any() and not ev.floor_hit.any() and not ev.nonfinite.any()
    v_in, v_out = _around(r, ev.table_bounce)
    e = -v_out[2] / v_in[2]
    assert 0.8 < e < 0.97, e                    # REFERENCE.md: e 0.85-0.97 across sources
    assert v_out[1] < 0 and abs(v_out[0]) < 1e-3  # keeps going toward the robot, no sideways kick
    assert v_out[1] > v_in[1]                   # friction takes some of the forward speed
    assert r["spin"][-1][0] > 5.0               # and turns it into topspin (+x for a ball going -y)
    bp = ev.table_bounce_pos[int(np.argmax(ev.table_bounce))]
    assert abs(bp[2] - C.BALL_RADIUS_M) < 3e-3 and abs(bp[0] - 0.2) < 1e-3 and -0.8 < bp[1] < -0.5


def test_mujoco_paddle_hit(fine):
    r = _case(fine, "paddle")
    ev = r["ev"]
    assert ev.paddle_hit.sum() == 1 and not ev.pass_through.any() and r["n_pt"] == 0
    assert not ev.table_bounce.any()
    v_in, v_out = _around(r, ev.paddle_hit)
    v_pad = np.array([0, 3.0, 0])
    e = -(v_out - v_pad)[1] / (v_in - v_pad)[1]
    assert v_out[1] > 5.0                       # returned toward the opponent, faster than the paddle
    assert 0.6 < e < 0.95, e                    # rubber 0.69-0.77 (Gossard), Gao's racket 0.9
    assert abs(v_out[0]) < 1e-2


def test_mujoco_drag_slows_topspin_dips_and_net_cross(fine):
    top, flat = _case(fine, "topspin"), _case(fine, "nospin")
    for r in (top, flat):
        assert not r["ev"].table_bounce.any() and not r["ev"].net_hit.any()
    t = N_ADV * S * STEP_S
    assert -6.0 < flat["vel"][-1][1] < -5.0     # drag: |v| falls (Kd 0.12 1/m: about 0.25 m/s in 40 ms)
    assert abs(0.6 - flat["pos"][-1][2] - 0.5 * C.GRAVITY_MPS2 * t ** 2) < 2e-3
    extra = flat["pos"][-1][2] - top["pos"][-1][2]
    want = 0.5 * MjxBallParams().magnus_km * 150.0 * 6.0 * t ** 2    # w x v = (150, 0, 0) x (0, -6, 0) = (0, 0, -900)
    assert 0.7 * want < extra < 1.3 * want, (extra, want)
    assert abs(top["pos"][-1][0]) < 1e-4
    ev = flat["ev"]
    assert ev.net_cross.sum() == 1 and not ev.net_hit.any()
    h = ev.net_cross_height_m[int(np.argmax(ev.net_cross))]
    assert abs(h - (0.6 - 0.5 * C.GRAVITY_MPS2 * (0.1 / 6.0) ** 2 - C.NET_HEIGHT_M)) < 2e-3


def test_mujoco_pass_through_keeps_going(fine):
    r = _case(fine, "through")
    assert r["ev"].pass_through.sum() >= 1 and r["ev"].n_pass_throughs.sum() == r["n_pt"] >= 1
    assert r["vel"][-1][1] < 0                  # it went through the blade, not back
