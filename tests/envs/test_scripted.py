"""The scripted controller's plan: a reachable paddle pose at the predicted ball crossing."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs.rally import RallyConfig, RallyEnv
from ttjax import robot, samplers, scripted


# Long tier since session 31 (the 10-minute suite; 20 s); tests/envs/test_pretrain.py runs the scripted hitter.
@pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
def test_plan_puts_the_paddle_on_the_predicted_ball_path():
    env = RallyEnv(RallyConfig(kinematics="chain"))
    boxes = samplers.distribution("s2r_oracle")
    throws = jax.vmap(lambda k: samplers.sample_throw(k, boxes, env.ball_model, env.ball_params))(
        jax.random.split(jax.random.key(5), 6))
    plans = jax.jit(jax.vmap(lambda th: scripted.plan(env, th)))(throws)
    assert float(plans.reachable.mean()) >= 0.8
    pos, rot = jax.vmap(lambda q: robot.chain_paddle_pose(env.limits.chain, q))(plans.q_hit)
    ok = np.asarray(plans.reachable)
    err = np.linalg.norm(np.asarray(pos - plans.hit_pos_m), axis=1)
    assert np.all(err[ok] < 0.01)
    assert np.all(np.asarray(rot[:, 1, 2])[ok] > 0.5)          # the face looks toward the opponent
    assert np.all(np.asarray(plans.hit_pos_m[:, 1]) <= scripted.HIT_PLANE_Y_M + 0.05)
    assert np.all((np.asarray(plans.t_hit_s) > 0.1) & (np.asarray(plans.t_hit_s) < 2.0))
