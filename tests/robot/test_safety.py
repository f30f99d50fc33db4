"""Property tests of the safety layer: for many random states, previous commands and
commands, the output obeys each guarantee of ttjax.robot.safety's docstring."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import robot
from ttjax.robot import safety
from ttjax.robot.commands import safe_sequence

DT_S = 1 / 75
N = 4096
TOL = 1e-5


@pytest.fixture(scope="module")
def lim():
    return robot.default_limits()


@pytest.fixture(scope="module")
def batch(lim):
    """Random q (some right at the limits), previous commands and wild commands."""
    k = jax.random.split(jax.random.PRNGKey(7), 5)
    q = jax.random.uniform(k[0], (N, 8), minval=lim.q_min, maxval=lim.q_max)
    # A quarter of the joints sit within a few mm / mrad of a limit, where braking binds.
    near = jax.random.uniform(k[3], (N, 8)) < 0.25
    side = jax.random.bernoulli(k[4], 0.5, (N, 8))
    edge = jnp.where(side, lim.q_max - 0.005 * jax.random.uniform(k[3], (N, 8)),
                     lim.q_min + 0.005 * jax.random.uniform(k[4], (N, 8)))
    q = jnp.where(near, edge, q)
    prev = jax.random.uniform(k[1], (N, 8), minval=-lim.qd_max, maxval=lim.qd_max)
    cmd = jax.random.uniform(k[2], (N, 8), minval=-3 * lim.qd_max, maxval=3 * lim.qd_max)
    out, scale = jax.jit(jax.vmap(lambda a, b, c: safety.safety_layer_with_scale(lim, a, b, c, DT_S)))(q, prev, cmd)
    return [np.asarray(x, np.float64) for x in (q, prev, cmd, out, scale)]


def test_velocity_position_and_braking_limits(lim, batch):
    q, _, _, qd, _ = batch
    qd_max, qdd_max = np.asarray(lim.qd_max), np.asarray(lim.qdd_max)
    q_min, q_max = np.asarray(lim.q_min), np.asarray(lim.q_max)
    assert np.all(np.abs(qd) <= qd_max * (1 + TOL))
    q_next = q + qd * DT_S
    assert np.all(q_next <= q_max + TOL) and np.all(q_next >= q_min - TOL)
    dist = np.where(qd > 0, q_max - q, q - q_min)
    assert np.all(np.abs(qd) <= np.sqrt(2 * qdd_max * np.maximum(dist, 0)) + 1e-4)
    # The tighter discrete bound the docstring states.
    half = 0.5 * qdd_max * DT_S
    assert np.all(np.abs(qd) <= np.sqrt(half ** 2 + 2 * qdd_max * np.maximum(dist, 0)) - half + 1e-4)


def test_acceleration_limit_holds_unless_a_hard_bound_forces(lim, batch):
    q, prev, _, qd, scale = batch
    lo, hi = (np.asarray(x, np.float64) for x in jax.vmap(lambda a: safety.joint_bounds(lim, a, DT_S))(jnp.asarray(q)))
    step = np.asarray(lim.qdd_max) * DT_S
    window_lo, window_hi = prev - step, prev + step
    compatible = (window_hi >= lo) & (window_lo <= hi)        # accel window meets the hard bounds
    free = compatible & (scale[:, None] == 1.0)
    assert free.mean() > 0.5                                  # most samples exercise this path
    assert np.all(np.abs(qd - prev)[free] <= np.broadcast_to(step, qd.shape)[free] + TOL)


def test_table_rule(lim, batch):
    q, _, _, qd, scale = batch
    lim64 = jax.tree.map(lambda a: np.asarray(a, np.float64), lim)
    clear = float(lim.table_clearance_m)
    checked = 0
    for i in np.flatnonzero(scale < 1.0)[:200]:
        h_now, over_now = safety._lowest_z(lim64, q[i], np)
        h_next, over_next = safety._lowest_z(lim64, q[i] + qd[i] * DT_S, np)
        if over_now or over_next:
            assert h_next >= min(h_now, clear) - 1e-5, i
            checked += 1
    assert checked > 10


def test_numpy_port_equals_jax(lim, batch):
    q, prev, cmd, qd, _ = batch
    lim_np = jax.tree.map(np.asarray, lim)
    got = np.stack([robot.safety_layer(lim_np, q[i], prev[i], cmd[i], DT_S, xp=np) for i in range(256)])
    np.testing.assert_allclose(got, qd[:256], atol=1e-4)


def test_closed_loop_never_leaves_limits_and_brakes_onto_the_table(lim):
    """Drive the paddle straight down onto the table (a command along -z of the paddle's
    Jacobian, held), and every joint at full speed toward a limit: the layer, run along its
    own trajectory, keeps the joints in range, the acceleration bounded, and the blade above
    the clearance height."""
    @jax.jit
    def start_and_push():
        q0 = robot.ik(lim, jnp.asarray([0.2, -1.1, 0.25]), jnp.asarray([0.0, 0.3, 1.0])).q
        jac = jax.jacfwd(lambda q: robot.chain_paddle_pose(lim.chain, q)[0])(q0)
        return q0, -jnp.linalg.pinv(jac)[:, 2] * 1.5          # ~1.5 m/s straight down
    q0, down = start_and_push()
    n = 90
    cmds = jnp.concatenate([jnp.tile(down, (n, 1)), jnp.tile(lim.qd_max * jnp.sign(jnp.arange(8) - 3.5), (n, 1))])
    safe, qs = jax.jit(lambda c: safe_sequence(lim, q0, c, DT_S))(cmds)
    safe, qs = np.asarray(safe), np.asarray(qs)
    assert np.all(qs <= np.asarray(lim.q_max) + TOL) and np.all(qs >= np.asarray(lim.q_min) - TOL)
    lows = np.asarray(jax.jit(jax.vmap(lambda x: robot.paddle_lowest_z(
        lim, *robot.chain_paddle_pose(lim.chain, x))))(jnp.asarray(qs[:n])))
    assert lows.min() >= float(lim.table_clearance_m) - 1e-4
    assert lows.min() < float(lim.table_clearance_m) + 0.02   # it really went down to the table
    acc = np.abs(np.diff(np.concatenate([np.zeros((1, 8)), safe]), axis=0)) / DT_S
    # Braking toward the table is gradual: no step beyond twice the joint acceleration limit.
    assert np.all(acc[:n] <= 2 * np.asarray(lim.qdd_max) + 1e-3)
