"""The rally env in every robot mode x kinematics path ({servo, dynamics} x {chain, mjx}), a few envs
and steps each: the default RallyConfig() (servo, mjx) included. One compiled reset + 10 steps of 2
envs per mode (CPU, idle 2-core VM: ~63 s for the four).

Checks: every mode steps without a fault, finitely, with the episode still running and the robot
moving the way it was commanded; the two kinematics paths put the paddle in the same place (the
same servo joints, the pose by mjx.kinematics or by the chain extracted from the MJCF).

Default tier: servo x {chain, mjx} and dynamics x chain. (dynamics, mjx) is in the long tier
(TTJAX_SLOW_TESTS=1): its program is mjx.step and mjx.kinematics together, the suite's largest
compile (trace + compile ~47 s of the file's ~130 s cold), and each of its parts has a default-tier
check: mjx.step in dynamics mode by (dynamics, chain), the env's mjx.kinematics paddle against the
chain's by the servo pair (the paddle pose is the same function of q in either robot mode, and in
dynamics mode the joints do not depend on the kinematics path)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.rally import RallyConfig, RallyEnv

N_ENVS, N_STEPS = 2, 10      # 133 ms: past Table 4's 64.5-71 ms action latency
CMD = jnp.asarray([0.3, -0.2, 0.4, -0.3, 0.3, 0.5, -0.4, 0.6])     # m/s, rad/s: well inside the limits
SLOW_TIER = os.environ.get("TTJAX_SLOW_TESTS") == "1"
ALL_MODES = [("servo", "chain"), ("servo", "mjx"), ("dynamics", "chain"), ("dynamics", "mjx")]
LONG_TIER_MODES = [("dynamics", "mjx")]
MODES = [m for m in ALL_MODES if SLOW_TIER or m not in LONG_TIER_MODES]      # those the fixture compiles
slow = pytest.mark.skipif(not SLOW_TIER, reason="long tier: make test-all")


def _run(env):
    @jax.jit
    def run(key):
        s = jax.vmap(env.reset)(jax.random.split(key, N_ENVS))
        q0 = s.data.q

        def body(s, _):
            s = jax.vmap(env.step)(s, jnp.broadcast_to(CMD, (N_ENVS, 8)))
            return s, (s.reward, s.metrics["physics_fault"], s.done)

        s, per_step = jax.lax.scan(body, s, None, length=N_STEPS)
        return q0, s, per_step

    return run(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def runs():
    out = {}
    for mode, kin in MODES:
        cfg = RallyConfig() if (mode, kin) == ("servo", "mjx") else RallyConfig(robot_mode=mode, kinematics=kin)
        if (mode, kin) == ("servo", "mjx"):
            assert (cfg.robot_mode, cfg.kinematics) == ("servo", "mjx")   # the default config is this case
        out[mode, kin] = jax.device_get(_run(RallyEnv(cfg)))
    return out


@pytest.mark.parametrize("mode,kin", [pytest.param(*m, marks=slow) if m in LONG_TIER_MODES else m for m in ALL_MODES])
def test_every_mode_steps_without_a_fault(runs, mode, kin):
    q0, s, (reward, fault, done) = runs[mode, kin]
    assert np.all(np.isfinite(s.obs)) and np.all(np.isfinite(reward))
    assert not np.any(fault) and not np.any(done)
    moved = s.data.q - q0
    # Every joint has moved the way it was commanded (servo lag or PD through the inertia: same sign).
    assert np.all(np.sign(moved) == np.sign(np.asarray(CMD))), (mode, kin, moved)


@pytest.mark.parametrize("mode", ["servo", pytest.param("dynamics", marks=slow)])
def test_the_kinematics_paths_agree(runs, mode):
    a, b = runs[mode, "chain"][1], runs[mode, "mjx"][1]
    np.testing.assert_allclose(a.data.q, b.data.q, atol=1e-5)
    np.testing.assert_allclose(a.data.paddle_pos, b.data.paddle_pos, atol=1e-4)
    np.testing.assert_allclose(a.data.paddle_rot, b.data.paddle_rot, atol=1e-4)
