"""The rally env's servo path with no servo_model and with a format-1 servo_model.json stays bit-identical
(issue 34: the coupled model, format 2, is an option beside them, not a change of them).

Each case: a compiled reset (one fixed throw) + 12 policy steps of 3 envs (kinematics: chain), fixed commands; the digest is
sha256 over the float32 bytes of the joints, velocities, the ball, the observations and the rewards after
every step. The expected digests were taken at 02f1421 (before the format-2 model existed) with
jax/jaxlib 0.x on the CPU (JAX_PLATFORMS=cpu, the suite's backend); a different XLA build may order its float
arithmetic differently, so the digests are of this CPU stack's numbers. ~10 s a case cold on the 2-core VM.
"""

import hashlib
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.rally import RallyConfig, RallyEnv

N_ENVS, N_STEPS = 3, 12
EXPECTED = {
    "default": "b3e7bb4b6339d6d24a4c801ca947b1a1634e012d28661a6bddcab6ab37a86863",
    "format1": "6444bb58f3755a7e008461325705f841866440ee4ca77d32a27e5b6b98e8a10f",
}


def _format1_file(path):
    from ttjax.robot import default_limits
    from ttjax.robot.servo import load_servo_params, save_servo_model

    p = load_servo_params()
    p = p.replace(delay_s=jnp.asarray([0.012, 0.008, 0.015, 0.010, 0.020, 0.007, 0.013, 0.018], jnp.float32),
                  delay_spread_s=jnp.full(8, 0.001, jnp.float32), wn_radps=jnp.zeros(8).at[3].set(70.0))
    save_servo_model(path, p, default_limits(), provenance={"how": "tests/envs/test_servo_model_rollout.py"})
    return str(path)


def digest(env) -> str:
    """sha256 of a short fixed rollout of `env` (see the module docstring)."""
    t = jnp.arange(N_STEPS, dtype=jnp.float32)[:, None, None] * env.dt
    phase = jnp.arange(8, dtype=jnp.float32)[None, None, :] + jnp.arange(N_ENVS, dtype=jnp.float32)[None, :, None]
    actions = 0.4 * env.limits.qd_max * jnp.sin(6.0 * t + phase)               # (T, B, 8) m/s, rad/s

    from ttjax.samplers import Throw

    f32 = lambda *v: jnp.asarray(v, jnp.float32)  # noqa: E731
    throw = Throw(pos_m=f32(0.3, 1.8, 0.3), vel_mps=f32(0.0, -5.0, 1.5), spin_radps=f32(0.0, 0.0, 0.0),
                  land_target_m=f32(0.3, -0.6), valid=jnp.asarray(True), rejected=jnp.asarray(0, jnp.int32),
                  component=jnp.asarray(0, jnp.int32))

    @jax.jit
    def run(key):      # a fixed throw (reset_with_throw): the throw sampler's compile is not what is tested
        s = jax.vmap(env.reset_with_throw, in_axes=(0, None))(jax.random.split(key, N_ENVS), throw)

        def body(s, a):
            s = jax.vmap(env.step)(s, a)
            return s, (s.data.q, s.data.qd, s.data.ball.pos, s.data.ball.vel, s.obs, s.reward)

        return jax.lax.scan(body, s, actions)[1]

    out = jax.device_get(run(jax.random.PRNGKey(3)))
    h = hashlib.sha256()
    for a in out:
        h.update(np.ascontiguousarray(np.asarray(a, np.float32)).tobytes())
    return h.hexdigest()


# The format-1 file in the long tier (session 31, for the 10-minute suite): it goes through the same
# servo_step as the default, with its own per-joint numbers.
LONG = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")


@pytest.mark.parametrize("case", ["default", pytest.param("format1", marks=LONG)])
def test_servo_rollout_is_bit_identical(case, tmp_path):
    model = "" if case == "default" else _format1_file(tmp_path / "servo_model.json")
    env = RallyEnv(RallyConfig(kinematics="chain", servo_model=model))
    assert digest(env) == EXPECTED[case]


if __name__ == "__main__":      # print the digests of this tree (how EXPECTED was taken)
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        for case in EXPECTED:
            model = "" if case == "default" else _format1_file(Path(tmp) / "servo_model.json")
            print(case, digest(RallyEnv(RallyConfig(kinematics="chain", servo_model=model))))
