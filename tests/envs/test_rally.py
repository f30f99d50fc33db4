"""The rally env on hand-made cases: a paddle in the ball's path returns it, latency delays the
observed ball by k physics steps, auto-reset draws fresh throws, non-finite states are faults.

One env and one compiled (auto-reset) step are shared by every test (CPU compile dominates).
"""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import rewards
from envs.rally import RallyConfig, RallyEnv
from envs.wrappers import AutoReset

B = 8


@pytest.fixture(scope="module")
def rig():
    env = RallyEnv(RallyConfig(kinematics="chain"))
    batch = AutoReset(env, max_resets=B)
    reset = jax.jit(lambda k: batch.reset(k, B))
    step = jax.jit(batch.step)
    return env, reset, step


def _set(ws, i, path, value):
    """Hand-edit one env `i` of a batched auto-reset state at dotted `path` of its env state."""
    node = ws.env
    for p in path.split("."):
        node = node[p] if isinstance(node, dict) else getattr(node, p)
    return ws.replace(env=ws.env.tree_replace({path: node.at[i].set(value)}))


def _put(ws, path, value):
    return ws.replace(env=ws.env.tree_replace({path: value}))


def test_episodes_end_with_bounded_rewards(rig):
    env, reset, step = rig
    ws = reset(jax.random.key(0))
    s = ws.env
    assert s.obs.shape == (B, 8, 11) and bool(jnp.all(s.metrics["throw_valid"] == 1))
    ends, totals = 0, np.zeros(B)
    for _ in range(230):  # > 200 policy steps: every first episode must have ended
        ws = step(ws, jnp.zeros((B, 8)))
        s = ws.env
        totals += np.asarray(s.reward)
        ends += int(s.done.sum())
        assert bool(jnp.all(jnp.isfinite(s.obs)))
    assert ends >= B
    # A still robot misses every ball: no hit, and no term leaves its Table 5 range.
    terms = np.stack([np.asarray(s.metrics[f"r_{t}"]) for t in rewards.TERMS], -1)
    assert float(s.metrics["hit"].sum()) == 0.0
    assert np.all(terms[:, :3] >= 0) and np.all(terms[:, 4:8] <= 1) and np.all(terms[:, 8:] <= 0)
    assert np.all(np.isfinite(totals))


def test_paddle_in_the_ball_path_returns_it(rig):
    env, reset, step = rig
    ws = reset(jax.random.key(1))
    pos, rot = np.asarray(ws.env.data.paddle_pos[0]), np.asarray(ws.env.data.paddle_rot[0])
    normal = rot[:, 2] * np.sign(rot[1, 2] or 1.0)   # the face looking toward the opponent
    ball_pos = pos + 0.05 * normal
    ball_vel = -4.0 * normal                           # straight at the blade
    ws = _set(ws, 0, "data.ball.pos", jnp.asarray(ball_pos, jnp.float32))
    ws = _set(ws, 0, "data.ball.vel", jnp.asarray(ball_vel, jnp.float32))
    s = step(ws, jnp.zeros((B, 8))).env
    assert float(s.metrics["hit"][0]) == 1.0
    assert float(s.metrics["r_state_transition"][0]) == 1.0
    assert float(s.metrics["sparse_reward"][0]) == 1.0
    assert float(s.reward[0]) >= 1.0
    assert float(s.data.ball.vel[0, 1]) > 0.0          # going back toward the opponent
    assert float(s.metrics["hit"][1:].sum()) == 0.0


@pytest.mark.parametrize("k_policy_steps", [1, 2])
def test_latency_of_k_physics_steps_delays_the_observed_ball(rig, k_policy_steps):
    env, reset, step = rig
    k = k_policy_steps * env.n_substeps                # k physics steps
    ws = reset(jax.random.key(2))
    delays = jnp.zeros((B, 11)).at[:, :3].set(float(k))
    ws = _put(ws, "info.obs_delay_steps", delays)
    true_ball = []
    for _ in range(6):
        ws = step(ws, jnp.zeros((B, 8)))
        true_ball.append(np.asarray(ws.env.data.ball.pos))
        ws = _put(ws, "info.obs_delay_steps", delays)
    assert float(ws.env.done.sum()) == 0.0
    seen = np.asarray(ws.env.obs[:, -1, :3])                # newest frame
    np.testing.assert_allclose(seen, true_ball[-1 - k_policy_steps], atol=1e-5)
    assert np.abs(seen - true_ball[-1]).max() > 1e-2   # and it is not the current ball


def test_auto_reset_draws_fresh_throws_and_latencies(rig):
    env, reset, step = rig
    ws = reset(jax.random.key(3))
    s = ws.env
    starts = [np.asarray(s.info["throw"].pos_m)]
    delays = [np.asarray(s.info["delays_s"])]
    for _ in range(3):
        ws = _put(ws, "info.step", jnp.full((B,), env.config.episode_steps - 1, jnp.int32))
        ws = step(ws, jnp.zeros((B, 8)))
        s = ws.env
        assert bool(jnp.all(s.done == 1)) and bool(jnp.all(s.info["just_reset"]))
        starts.append(np.asarray(s.info["throw"].pos_m))
        delays.append(np.asarray(s.info["delays_s"]))
        assert bool(jnp.all(s.info["step"] == 0))
    starts = np.concatenate(starts)
    delays = np.concatenate(delays)
    assert len(np.unique(starts.round(6), axis=0)) == len(starts)
    assert len(np.unique(delays.round(7), axis=0)) == len(delays)
    assert int(ws.cursor) == 3 * B                     # each pooled throw used once
    s = step(ws, jnp.zeros((B, 8))).env                # the new episodes run
    assert bool(jnp.all(s.done == 0)) and bool(jnp.all(s.info["step"] == 1))


def test_non_finite_state_is_a_counted_fault(rig):
    env, reset, step = rig
    ws = reset(jax.random.key(4))
    ws = _set(ws, 2, "data.ball.vel", jnp.full(3, jnp.nan))
    s = step(ws, jnp.zeros((B, 8))).env
    assert float(s.metrics["physics_fault"][2]) == 1.0 and float(s.done[2]) == 1.0
    assert float(s.reward[2]) == 0.0
    assert float(s.metrics["physics_fault"].sum()) == 1.0
    assert bool(jnp.all(jnp.isfinite(s.obs))) and bool(jnp.all(jnp.isfinite(s.data.ball.pos)))


def test_bad_env_config_is_one_line_input_error(tmp_path):
    from ttjax import config
    from ttjax.errors import InputError

    f = tmp_path / "env.yaml"
    f.write_text("robot_mode: servo\nsubsteps: 3\nrobot_mode_typo: 1\n")
    with pytest.raises(InputError, match=r"env.yaml:3.*robot_mode_typo"):
        config.load(RallyConfig, f)
    f.write_text("robot_mode: torque\n")
    with pytest.raises(InputError, match=r"env.yaml:1.*robot_mode.*servo"):
        config.load(RallyConfig, f)
    f.write_text("ball_distribution: player7_M0\n")
    with pytest.raises(InputError, match="unknown ball distribution"):
        RallyEnv(config.load(RallyConfig, f))
    f.write_text("speed:\n  chain_products: fast\n")
    with pytest.raises(InputError, match=r"env.yaml:2.*speed.chain_products.*one of"):
        config.load(RallyConfig, f)


def test_speed_switches_reach_the_ball_and_the_chain():
    """env.speed sets the ball step's unroll and the chain's products (defaults: today's behaviour)."""
    from envs.rally import RallySpeed

    default = RallyConfig()
    assert default.speed == RallySpeed(unroll_impacts=False, chain_products="auto")
    env = RallyEnv(RallyConfig(kinematics="chain", speed=RallySpeed(unroll_impacts=True, chain_products="matmul")))
    assert env.ball_model.unroll_impacts and env.limits.chain.products == "matmul"


# Long tier since session 31 (the 10-minute suite; 16 s, its own env compile).
@pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
def test_a_fitted_bounce_scatter_is_drawn_per_episode_and_turns_the_bounce(tmp_path):
    """A ball model whose bounces do not repeat (sysid's bounce_scatter: the mean tilt of the table's
    contact normal and its spread in its extra) gives each episode its own tilt, drawn from them,
    and the env's bounce turns about it."""
    from ttjax import ball

    model, params = ball.isr_model()
    scatter = np.array([0.015, 0.01], np.float32)
    path = tmp_path / "ball_model.json"
    mean = np.array([0.004, -0.002], np.float32)
    spin_scatter, e_scatter = np.array([20.0, 5.0, 10.0], np.float32), np.float32(0.01)
    ball.save_model(path, model, params.replace(extra={ball.TABLE_NORMAL_SCATTER: jnp.asarray(scatter),
                                                       ball.TABLE_NORMAL_TILT: jnp.asarray(mean),
                                                       ball.TABLE_SPIN_SCATTER: jnp.asarray(spin_scatter),
                                                       ball.TABLE_RESTITUTION_SCATTER: jnp.asarray(e_scatter),
                                                       ball.DRAG_KD_SCATTER: jnp.float32(0.004)}))
    env = RallyEnv(RallyConfig(kinematics="chain", ball_model=str(path)))
    states = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.key(0), 256))
    tilt = np.asarray(states.info["bounce_tilt_rad"])
    np.testing.assert_allclose(tilt.std(0), scatter, rtol=0.15)
    assert np.all(np.abs(tilt.mean(0) - mean) < 3 * scatter / 16)
    # the restitution and spin changes of bounce_scatter / bounce_spin_scatter, drawn about 0 the same way
    kick, de = np.asarray(states.info["bounce_spin_kick_radps"]), np.asarray(states.info["bounce_restitution_kick"])
    np.testing.assert_allclose(kick.std(0), spin_scatter, rtol=0.15)
    assert de.shape == (256,) and de.std() == pytest.approx(e_scatter, rel=0.15)
    assert abs(np.corrcoef(kick[:, 0], tilt[:, 0])[0, 1]) < 0.2          # independent draws
    # and drag_scatter's drag offset of the flight
    dkd = np.asarray(states.info["drag_kd_offset_per_m"])
    assert dkd.shape == (256,) and dkd.std() == pytest.approx(0.004, rel=0.15)
    # one policy step that meets the table: the same state with no tilt and with one
    s = jax.tree_util.tree_map(lambda a: a[0], states)
    s = s.replace(data=s.data.replace(ball=ball.BallState.make((0.1, -0.5, 0.03), (0.0, -4.0, -3.0))))
    step = jax.jit(env.step)
    flat, tilted = (step(s.replace(info={**s.info, "bounce_tilt_rad": jnp.asarray(a, jnp.float32)}), jnp.zeros(8))
                    for a in ([0.0, 0.0], [0.05, 0.0]))
    v0, v1 = np.asarray(flat.data.ball.vel), np.asarray(tilted.data.ball.vel)
    assert v0[2] > 0 and v1[2] > 0                       # both bounced
    assert v1[1] < v0[1] - 0.1                           # the normal tilted toward -y sends it on faster along -y
    # the episode's spin change is added to the spin the bounce leaves with
    spun = step(s.replace(info={**s.info, "bounce_tilt_rad": jnp.zeros(2), "bounce_spin_kick_radps": jnp.asarray(
        s.info["bounce_spin_kick_radps"]) + jnp.asarray([0.0, 0.0, 50.0])}), jnp.zeros(8))
    flat = step(s.replace(info={**s.info, "bounce_tilt_rad": jnp.zeros(2)}), jnp.zeros(8))
    assert float(spun.data.ball.spin[2] - flat.data.ball.spin[2]) == pytest.approx(50.0, abs=1.0)
    # the episode's drag offset slows its ball in the air
    air = s.replace(data=s.data.replace(ball=ball.BallState.make((0.1, -0.5, 0.6), (0.0, -4.0, 0.0))))
    slow, fast = (step(air.replace(info={**air.info, "drag_kd_offset_per_m": jnp.float32(d)}), jnp.zeros(8))
                  for d in (0.05, 0.0))
    assert float(slow.data.ball.vel[1]) > float(fast.data.ball.vel[1]) + 1e-3     # less speed along -y


def test_throw_boxes_are_an_env_parameter(rig):
    """A sweep batches its players as the env's throw boxes (with_throw_boxes, vmapped over the
    boxes): with player 3's boxes the rig's env (s2r_oracle) draws what player 3's own env draws."""
    from ttjax import samplers

    env, _, _ = rig
    p3 = RallyEnv(RallyConfig(kinematics="chain", ball_distribution="player3_M0"))
    keys = jax.random.split(jax.random.PRNGKey(4), 4)
    both = jax.tree_util.tree_map(lambda *x: jnp.stack(x), samplers.distribution("s2r_oracle"),
                                  samplers.distribution("player3_M0"))

    @jax.jit
    def draw(keys, both):                                    # one compile for both sides
        return (jax.vmap(p3.sample_throw)(keys),
                jax.vmap(lambda b: jax.vmap(env.with_throw_boxes(b).sample_throw)(keys))(both))

    want, per_box = draw(keys, both)
    jax.tree_util.tree_map(lambda a, b: np.testing.assert_allclose(a[1], b, rtol=1e-5, atol=1e-6), per_box, want)
    first = jax.tree_util.tree_leaves(per_box)[0]
    assert not np.allclose(np.asarray(first[0]), np.asarray(first[1]))   # the other player's throws differ
