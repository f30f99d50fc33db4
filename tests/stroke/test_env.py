"""The stroke env (seed 001 Sec. 3.2, 4.1): frame conversion, the noisy-observation predictor,
Eq. 11-20 rewards and metrics, real strokes through ttjax.ball, and save/reload of an agent."""

import dataclasses
import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import stroke as S
from ttjax import constants as C

N = 64
POOL = 256   # launched balls per test env (the default is Table 2's 10,000 / 1000)


@pytest.fixture(scope="module")
def env():
    return S.StrokeEnv(S.StrokeConfig(ranges="evaluation", pool_size=POOL))


@pytest.fixture(scope="module")
def batch(env):
    reset = jax.jit(jax.vmap(env.reset))
    step = jax.jit(jax.vmap(env.step))
    states = reset(jax.random.split(jax.random.PRNGKey(0), N))
    return reset, step, states


def test_seed_frame_maps_table_geometry():
    target = np.asarray(S.seed_to_world_pos(jnp.asarray([2.55, 0.0, 0.0])))
    assert 0 < target[1] < C.TABLE_HALF_LENGTH_M and abs(target[0]) < 1e-6   # opponent's half
    assert S.hitting_plane_world_y() < -C.TABLE_HALF_LENGTH_M                 # behind our end line
    p = jnp.asarray([0.675, 0.3, 0.1])
    np.testing.assert_allclose(np.asarray(S.world_to_seed_pos(S.seed_to_world_pos(p))), p, atol=1e-6)
    # seed +y (across) is world -x, seed +x (toward the opponent) is world +y
    np.testing.assert_allclose(np.asarray(S.seed_to_world_vec(jnp.asarray([1.0, 2.0, 3.0]))), [-2, 1, 3], atol=1e-6)


def test_observation_is_a_prediction_from_noisy_frames(env, batch):
    _, _, states = batch
    err = np.linalg.norm(np.asarray(states.info["predicted"].pos - states.data.pos), axis=-1)
    verr = np.linalg.norm(np.asarray(states.info["predicted"].vel - states.data.vel), axis=-1)
    assert 1e-4 < np.median(err) < 0.02 and np.median(verr) < 0.5      # noisy, but a good fit
    quiet = S.StrokeEnv(S.StrokeConfig(ranges="evaluation", position_noise_std_m=0.0, pool_size=POOL))
    s = jax.jit(jax.vmap(quiet.reset))(jax.random.split(jax.random.PRNGKey(0), 16))
    perr = np.linalg.norm(np.asarray(s.info["predicted"].pos - s.data.pos), axis=-1)
    assert np.max(perr) < 2e-3                                          # the model-based fit is exact-ish
    # the policy sees the prediction, normalised; the true state is kept out of obs
    pred_seed = np.asarray(states.info["predicted_seed"])
    np.testing.assert_allclose(np.asarray(states.obs), np.asarray(jax.vmap(env.normalize)(pred_seed)), atol=1e-6)
    true_lo, true_hi = np.asarray(S.state_ranges("evaluation")).T
    ts = np.asarray(states.info["true_seed"])
    assert np.all(ts >= true_lo - 1e-6) and np.all(ts <= true_hi + 1e-6)


def test_incoming_balls_are_launched_and_in_table2(env):
    """Each pooled hitting state is a ball flown from the opponent's side with one bounce on the
    robot's half, inside the evaluation column, and the pool spans most of each range."""
    from envs import stroke_serve as V

    pool = np.asarray(env.pool)
    assert pool.shape == (POOL, 9) and np.all(np.isfinite(pool))
    lo, hi = np.asarray(S.state_ranges("evaluation")[:9]).T
    assert np.all(pool >= lo - 1e-6) and np.all(pool <= hi + 1e-6)
    span = (pool.max(0) - pool.min(0))[1:] / (hi - lo)[1:]
    assert np.all(span > 0.5), span
    # the pool is a pure function of its config (what the .cache/stroke_pools file relies on)
    assert V.launch_ranges(S.tables()) is S.tables()["incoming_launch"]


def test_rewards_eq11_to_20():
    land, h = jnp.asarray([2.25, 0.4]), jnp.asarray(0.273)
    vec, r_d, scalar, dist, h_err = S.rewards(land, h, jnp.bool_(True))
    np.testing.assert_allclose(np.asarray(vec), np.exp(-np.array([0.3, 0.4, 0.1])), rtol=1e-5)
    np.testing.assert_allclose(float(r_d), math.exp(-0.5), rtol=1e-5)
    np.testing.assert_allclose(float(scalar), math.exp(-0.5 * (0.5 + 0.1)), rtol=1e-5)
    vec, r_d, scalar, _, _ = S.rewards(land, h, jnp.bool_(False))
    assert np.all(np.asarray(vec) == 0) and float(r_d) == 0 and float(scalar) == 0
    m = S.summary_metrics(math.exp(-0.25), math.exp(-0.2), 0.9)
    assert abs(m["eps_d_cm"] - 25.0) < 1e-6 and abs(m["eps_h_cm"] - 20.0) < 1e-6 and m["success_rate"] == 0.9


def test_strokes_fly_through_ttjax_ball(env, batch):
    _, step, states = batch
    g = jnp.linspace(-1, 1, 5)
    grid = jnp.stack(jnp.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    out = jax.jit(jax.vmap(lambda a: step(states, jnp.broadcast_to(a, (N, 3)))))(grid)
    m = {k: np.asarray(v) for k, v in out.metrics.items()}
    succ = m["success"].astype(bool)
    assert 0.005 < succ.mean() < 0.5                      # a real aiming problem
    assert succ.any(axis=0).mean() > 0.25                  # a coarse 5^3 grid returns many balls
    rew = np.asarray(out.reward)
    assert np.all(rew[~succ] == 0) and np.all(rew[succ] > 0)   # Eq. 14
    # every failure has a named cause, and nothing blew up
    cause = m["miss"] + m["net_hit"] + m["own_side"] + m["long_or_wide"]
    assert np.all(cause[~succ] >= 1) and m["physics_fault"].sum() == 0
    # success landings are on the opponent's half, with the net crossed above the net
    assert np.all(m["height_error_m"][succ] >= 0) and np.all(m["distance_m"][succ] < 2.0)


# Long tier since session 31 (the 10-minute suite; 20-26 s); the rally trainer's resume is tested in the default tier.
@pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
def test_saved_agent_evaluates_identically(tmp_path, env):
    from ttjax.learners import td3
    from ttjax.trainers import stroke as trainer

    cfg = trainer.StrokeTrainConfig(algo=td3.TD3Config(hidden=(32, 32), eval_episodes=N),
                                    env=S.StrokeConfig(pool_size=POOL))
    agent = td3.init(jax.random.PRNGKey(3), cfg.algo, env.observation_size, env.action_size)
    batched = jax.tree.map(lambda x: x[None], agent)
    trainer.save_agent(tmp_path, 7, batched, cfg)
    loaded, meta = trainer.load_agent(tmp_path, cfg, env, seeds=1)
    assert meta["epoch"] == 7
    a = trainer.evaluate_agent(agent, cfg, env)
    b = trainer.evaluate_agent(jax.tree.map(lambda x: x[0], loaded), cfg, env)
    assert a == b
    for x, y in zip(jax.tree.leaves(batched), jax.tree.leaves(loaded)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_fly_to_landing_is_landing_of_the_rollout(env, batch):
    """The early-stopping flight gives `landing` of the whole `ttjax.ball.rollout` for every
    ball that does not reach the floor (a floor ball is a failure either way)."""
    from ttjax import ball

    _, _, states = batch
    act = jax.random.uniform(jax.random.PRNGKey(5), (N, 3), minval=-1, maxval=1) * 0.5 + jnp.asarray([0.2, 0.2, 0.0])
    hit = jax.jit(jax.vmap(lambda s, a: ball.paddle_impact(env.ball_params, s.data, env.racket(s, a))))(states, act)
    old = jax.jit(jax.vmap(lambda h: S.landing(*ball.rollout(env.ball_model, env.ball_params, h, env.n_flight, 0.01), 0.01)))(hit)
    new = jax.jit(jax.vmap(lambda h: S.fly_to_landing(env.ball_model, env.ball_params, h, env.n_flight, 0.01)))(hit)
    keep = ~np.asarray(old["floor_hit"])
    landed = keep & np.asarray(old["landed"])
    assert landed.mean() > 0.3
    # The outcomes exactly; the landing point, flight time and net height to 1 um / 1 us: under the tests' XLA
    # flags (tests/conftest.py: the classic CPU emitters) the two compiled programs round 2 of 162 coordinates
    # 1 ulp apart (3e-8 m); a different landing step or crossing would be off by millimetres.
    for k in ("landed", "crossed", "net_hit", "fault"):
        np.testing.assert_array_equal(np.asarray(old[k])[keep], np.asarray(new[k])[keep], err_msg=k)
    np.testing.assert_allclose(np.asarray(old["pos"])[keep], np.asarray(new["pos"])[keep], rtol=0, atol=1e-6)
    np.testing.assert_allclose(np.asarray(old["flight_s"])[landed], np.asarray(new["flight_s"])[landed], rtol=0, atol=1e-6)
    crossed = keep & np.asarray(old["crossed"])
    np.testing.assert_allclose(np.asarray(old["net_height_m"])[crossed], np.asarray(new["net_height_m"])[crossed],
                               rtol=0, atol=1e-6)
