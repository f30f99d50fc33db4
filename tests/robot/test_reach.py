"""The paddle reaches where seed 000 Table 9 S2R-Oracle balls cross the robot's end line
(y = -1.37) after their bounce. Measured with 256 throws: see `python -m ttjax.robot.reach`."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import constants, robot
from ttjax.robot.reach import END_LINE_Y_M, end_line_crossings, reach

REACH_FLOOR = 0.9


def test_s2r_oracle_end_line_crossings_are_reachable():
    lim = robot.default_limits()
    n = 32
    cross = jax.jit(end_line_crossings, static_argnums=(1,))(jax.random.PRNGKey(21), n)
    valid = np.asarray(cross.valid)
    assert valid.mean() >= 0.9                       # nearly every throw crosses after its bounce
    pos = np.asarray(cross.pos_m)[valid]
    np.testing.assert_allclose(pos[:, 1], END_LINE_Y_M, atol=1e-4)
    assert np.all(pos[:, 2] > constants.BALL_RADIUS_M)  # above the table surface
    assert np.all(np.asarray(cross.vel_mps)[valid][:, 1] < 0)  # coming toward the robot
    res = jax.jit(lambda t, k: reach(lim, t, k, n_random=2))(jnp.asarray(pos), jax.random.PRNGKey(3))
    fraction = float(np.mean(np.asarray(res.success)))
    print(f"S2R-Oracle end-line reach fraction: {fraction:.3f} of {len(pos)} crossings")
    assert fraction >= REACH_FLOOR
