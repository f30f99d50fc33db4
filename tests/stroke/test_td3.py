"""The DDPG/TD3 family's mechanics (seed 001 Sec. 3.2, Algorithm 1) on small real networks:
the critic regresses onto the reward vector, argmax exploration keeps the highest-||Q||
candidate, the twin critics are read per Eq. 15."""

import dataclasses
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.learners import td3

OBS, ACT = 11, 3


@pytest.fixture(scope="module")
def small():
    cfg = td3.TD3Config(hidden=(32, 32), batch_size=64, buffer_size=256, learning_rate=3e-3,
                        argmax_samples=8, nonnegative_score=False)
    return cfg, td3.networks(cfg, ACT)


def test_twin_select_takes_smaller_norm_per_sample():
    rng = np.random.default_rng(0)
    q1, q2 = rng.normal(size=(2, 50, 3)).astype(np.float32)
    got = np.asarray(td3.twin_select(jnp.stack([q1, q2]), vector_q=True))
    for i in range(50):
        want = q1[i] if np.linalg.norm(q1[i]) < np.linalg.norm(q2[i]) else q2[i]
        np.testing.assert_array_equal(got[i], want)
    # nonnegative score: ||max(Q, 0)||, so a large negative estimate does not win
    got = np.asarray(td3.twin_select(jnp.stack([q1, q2]), True, nonnegative=True))
    for i in range(50):
        n1, n2 = np.linalg.norm(np.maximum(q1[i], 0)), np.linalg.norm(np.maximum(q2[i], 0))
        np.testing.assert_array_equal(got[i], q1[i] if n1 < n2 else q2[i])
    assert float(td3.q_score(jnp.asarray([-5.0, 0.0, 0.0]), True, True)) < float(
        td3.q_score(jnp.asarray([0.5, 0.0, 0.0]), True, True))
    # 1-D Q: the smaller value (TD3's clipped double Q)
    s1, s2 = rng.normal(size=(2, 50, 1)).astype(np.float32)
    np.testing.assert_array_equal(np.asarray(td3.twin_select(jnp.stack([s1, s2]), False)), np.minimum(s1, s2))


def test_argmax_exploration_keeps_largest_norm_candidate(small):
    cfg, (actor, critic) = small
    state = td3.init(jax.random.PRNGKey(1), cfg, OBS, ACT)
    obs = jax.random.uniform(jax.random.PRNGKey(2), (OBS,), minval=-1, maxval=1)
    # One compile each for explore and for one raw critic (op by op, the loops below compiled every
    # primitive of both: ~10 s of the file's cold time); the same functions, the same checks.
    explore = jax.jit(lambda ap, cp, o, k: td3.explore(actor, critic, ap, cp, o, k, cfg))
    one_critic = jax.jit(lambda cp, i, x: critic.apply(jax.tree.map(lambda p: p[i], cp), x))
    for k in range(5):
        a, cands, scores = explore(state.actor_params, state.critic_params, obs, jax.random.PRNGKey(10 + k))
        assert cands.shape == (cfg.argmax_samples, ACT)
        # recompute ||Q|| of each candidate from the raw critics and Eq. 15 by hand
        norms = []
        for c in np.asarray(cands):
            qs = [np.asarray(one_critic(state.critic_params, i, jnp.concatenate([obs, jnp.asarray(c)])))
                  for i in range(2)]
            q = qs[0] if np.linalg.norm(qs[0]) < np.linalg.norm(qs[1]) else qs[1]
            norms.append(np.linalg.norm(q))
        np.testing.assert_allclose(np.asarray(scores), norms, rtol=1e-5)
        np.testing.assert_array_equal(np.asarray(a), np.asarray(cands)[int(np.argmax(norms))])
        mu = np.asarray(actor.apply(state.actor_params, obs))
        assert np.all(np.abs(np.asarray(cands) - mu) > 0)  # every candidate is a noisy draw
    plain = dataclasses.replace(cfg, argmax=False)
    _, cands, _ = td3.explore(actor, critic, state.actor_params, state.critic_params, obs,
                              jax.random.PRNGKey(3), plain)
    assert cands.shape == (1, ACT)


def test_critic_target_is_the_reward_vector(small):
    """A bandit has no next state: after updates on a buffer the critics fit r(s, a) itself."""
    cfg, (actor, critic) = small
    state = td3.init(jax.random.PRNGKey(0), cfg, OBS, ACT)
    k1, k2 = jax.random.split(jax.random.PRNGKey(4))
    obs = jax.random.uniform(k1, (256, OBS), minval=-1, maxval=1)
    act = jax.random.uniform(k2, (256, ACT), minval=-1, maxval=1)
    # a reward vector that depends on both state and action, like Eq. 11-13
    rew = jnp.exp(-jnp.abs(act - 0.5 * obs[:, :3]))
    state = state.replace(buffer=state.buffer.add(obs, act, rew))
    loss0 = float(td3.critic_loss(critic, state.critic_params, obs, act, rew))
    step = jax.jit(lambda s, k: td3.update(s, k, cfg, ACT))
    for i in range(500):
        state, logs = step(state, jax.random.PRNGKey(100 + i))
    qs = np.asarray(td3.critic_q(critic, state.critic_params, obs, act))
    assert qs.shape == (2, 256, 3)
    err = np.mean((qs - np.asarray(rew)[None]) ** 2, axis=(1, 2))
    var = float(np.var(np.asarray(rew)))
    assert np.all(err < 0.25 * var), (err, var)    # both critics explain most of r
    assert float(td3.critic_loss(critic, state.critic_params, obs, act, rew)) < 0.25 * loss0
    # the loss is Eq. 8 summed over the two critics
    by_hand = np.sum(np.mean(np.sum((qs - np.asarray(rew)[None]) ** 2, axis=-1), axis=-1))
    np.testing.assert_allclose(float(td3.critic_loss(critic, state.critic_params, obs, act, rew)),
                               by_hand, rtol=1e-4)
    # every call is one critic update (the actor moves on every policy_delay-th)
    assert int(state.updates) == 500


def test_actor_ascends_q_norm(small):
    """Eq. 9: an actor step raises ||Q(s, mu(s))|| of the Eq. 15 critic."""
    cfg, (actor, critic) = small
    state = td3.init(jax.random.PRNGKey(5), cfg, OBS, ACT)
    obs = jax.random.uniform(jax.random.PRNGKey(6), (64, OBS), minval=-1, maxval=1)
    loss = lambda p: td3.actor_loss(actor, critic, p, state.critic_params, obs, True)  # noqa: E731
    before = float(loss(state.actor_params))
    g = jax.grad(loss)(state.actor_params)
    after = float(loss(jax.tree.map(lambda p, d: p - 1e-2 * d, state.actor_params, g)))
    assert after < before


def test_update_group_is_delay_updates_in_order(small):
    """Training scans `update_group` (no batched `cond` under vmap): the same arithmetic, keys
    and order as `policy_delay` calls of `update`, bit for bit."""
    cfg, _ = small
    state = td3.init(jax.random.PRNGKey(7), cfg, OBS, ACT)
    k1, k2, k3 = jax.random.split(jax.random.PRNGKey(8), 3)
    obs = jax.random.uniform(k1, (256, OBS), minval=-1, maxval=1)
    act = jax.random.uniform(k2, (256, ACT), minval=-1, maxval=1)
    state = state.replace(buffer=state.buffer.add(obs, act, jnp.exp(-jnp.abs(act))))
    keys = jax.random.split(k3, 6)
    update = jax.jit(lambda s, k: td3.update(s, k, cfg, ACT))
    update_group = jax.jit(lambda s, k: td3.update_group(s, k, cfg, ACT))
    one = state
    for k in keys:
        one, _ = update(one, k)
    grp = state
    for k in keys.reshape(3, 2, 2):
        grp, logs = update_group(grp, k)
    assert int(one.updates) == int(grp.updates) == 6
    for x, y in zip(jax.tree.leaves((one.actor_params, one.critic_params)),
                    jax.tree.leaves((grp.actor_params, grp.critic_params))):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


class _Bandit:
    """A cheap one-step env: reward exp(-|a - 0.3 s|) per component, obs uniform."""
    observation_size, action_size = OBS, ACT

    def reset(self, key):
        from envs.base import State
        obs = jax.random.uniform(key, (OBS,), minval=-1, maxval=1)
        return State(data=obs, obs=obs, reward=jnp.zeros(3), done=jnp.bool_(False),
                     metrics={"success": jnp.float32(0)}, info={})

    def step(self, state, action):
        r = jnp.exp(-jnp.abs(action - 0.3 * state.obs[:3]))
        return state.replace(reward=r, done=jnp.bool_(True), metrics={"success": jnp.float32(1)})


# Long tier since session 31 (the 10-minute suite; 19 s); the other TD3 tests stay.
@pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")
def test_schedule_counts_from_run_start_under_vmap():
    """Seeds vmapped: no updates before `update_after`, random actions before `start_episodes`,
    one actor step per `policy_delay` critic steps, and epochs run in blocks (with their
    first epoch) give the run all at once."""
    # Two epochs: the one-epoch halves of the resumed run share one compile.
    cfg = td3.TD3Config(hidden=(16,), batch_size=16, buffer_size=64, epochs=2, episodes_per_epoch=8,
                        update_every=4, update_after=10, start_episodes=8, eval_episodes=8,
                        argmax_samples=4)
    env = _Bandit()
    start, run_epochs = td3.make_parts(cfg, env)
    keys = jnp.stack([jax.random.PRNGKey(0), jax.random.PRNGKey(1)])
    state, ev, ek = jax.vmap(start)(keys)
    run = jax.jit(jax.vmap(run_epochs, in_axes=(0, 0, 0, None)))
    whole, rows = run(state, ev, ek, 0)
    # chunks of 4 episodes; those ending at 12 and 16 are past update_after = 10
    assert np.asarray(rows["updates"]).tolist() == [[0, 8]] * 2
    assert np.asarray(rows["episodes"]).tolist() == [[8, 16]] * 2
    s1, _ = run(state, ev, ek[:, :1], 0)
    s2, _ = run(s1, ev, ek[:, 1:], 1)
    for x, y in zip(jax.tree.leaves(whole), jax.tree.leaves(s2)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))
    # the first 8 buffer entries are uniform random actions, not mu(s) + 0.1 noise; later
    # ones are argmax draws around mu (buffer of 64 holds all 16)
    mu = np.asarray(jax.vmap(lambda s, o: td3.act(s, o, cfg, ACT))(state, whole.buffer.obs))
    dev = np.abs(np.asarray(whole.buffer.act) - mu)
    assert np.max(dev[:, :8]) > 0.5 and np.max(dev[:, 8:12]) < 0.6
