"""The 976-parameter CNN, the MLP, observation normalization, and ES on a real small task."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from reacher_env import Reacher

from ttjax import policies
from ttjax.learners import es


def test_cnn_has_976_parameters_and_8_scaled_actions():
    pol = policies.cnn((8, 11), 8)
    params = pol.init(jax.random.PRNGKey(0))
    assert policies.n_params(params) == 976
    # Layers 1, 2 gated (tanh and gate convs), layer 3 plain: the count by layer.
    per_layer = [policies.n_params(params[f"conv{i}"]) for i in (1, 2, 3)]
    assert per_layer == [2 * (2 * 11 * 8 + 8), 2 * (2 * 8 * 12 + 12), 2 * 12 * 8 + 8]
    scale = jnp.arange(1.0, 9.0)
    obs = 3.0 * jax.random.normal(jax.random.PRNGKey(1), (8, 11))
    action = pol.apply(params, obs, scale)
    assert action.shape == (8,) and bool(jnp.all(jnp.abs(action) <= scale))
    fp = policies.flat(pol, jax.random.PRNGKey(0))
    assert fp.dim == 976
    np.testing.assert_array_equal(fp.apply(fp.theta0, obs, scale), action)
    with pytest.raises(ValueError, match="observation steps"):
        policies.cnn((7, 11), 8)


def test_cnn_uses_the_whole_history():
    pol = policies.cnn((8, 11), 8)
    params = pol.init(jax.random.PRNGKey(0))
    obs = jax.random.normal(jax.random.PRNGKey(1), (8, 11))
    # Receptive field 1 + 1 + 2 + 4 = 8 steps: the oldest row changes the action.
    assert not np.allclose(pol.apply(params, obs, 1.0), pol.apply(params, obs.at[0].add(1.0), 1.0))


def test_mlp_option():
    pol = policies.make(policies.PolicyConfig(kind="mlp", mlp_hidden=(16,)), (8, 11), 8)
    params = pol.init(jax.random.PRNGKey(0))
    assert policies.n_params(params) == 88 * 16 + 16 + 16 * 8 + 8
    assert pol.apply(params, jnp.ones((8, 11)), 2.0).shape == (8,)


def test_obs_norm_matches_batch_statistics():
    rng = np.random.default_rng(0)
    batches = [rng.normal(3.0, 2.0, size=(n, 11)).astype(np.float32) * np.arange(1, 12) for n in (40, 7, 200)]
    norm = policies.ObsNorm.create(11)
    for b in batches:
        m = policies.ObsMoments.zeros(11)
        for row in b.reshape(-1, 1, 11):  # rows one at a time, as a rollout adds them
            m = m.add(jnp.asarray(row), norm.mean, 1.0)
        m = m.add(jnp.asarray(b[:1] * 1e6), norm.mean, 0.0)  # weight 0 (dead or faulted) is ignored
        norm = policies.merge_moments(norm, m)
    data = np.concatenate(batches)
    assert float(norm.count) == len(data)
    np.testing.assert_allclose(norm.mean, data.mean(0), rtol=1e-4)
    np.testing.assert_allclose(norm.var, data.var(0, ddof=1), rtol=1e-3)
    z = norm.normalize(jnp.asarray(data), clip=100.0)
    np.testing.assert_allclose(np.asarray(z).std(0), 1.0, atol=1e-2)


# ------------------------------------------------------------------ ES on the reacher task
CFG = es.preset("bgs_sim", n_directions=16, n_repeats=2, horizon=40, step_size=0.05, sigma=0.05)


@pytest.fixture(scope="module")
def reacher_setup():
    env = Reacher()
    fp = policies.flat(policies.cnn((8, 11), 8), jax.random.PRNGKey(0))
    update = jax.jit(es.make_update(env, fp, CFG, jnp.ones(8)))
    evaluate = jax.jit(es.make_evaluate(env, fp, 40, jnp.ones(8), n_episodes=64))
    state0 = es.Strategy(CFG).init(None, fp.theta0, 11)
    return env, fp, update, evaluate, state0


def _run(update, state, key, n):
    for _ in range(n):
        state, metrics = update(state, key)
    return state, metrics


def test_bgs_improves_reacher_return(reacher_setup):
    _, _, update, evaluate, state0 = reacher_setup
    key = jax.random.PRNGKey(11)
    before = float(evaluate(state0.theta, state0.obs_norm, jax.random.PRNGKey(99))["mean_return"])
    state, metrics = _run(update, state0, key, 60)
    after = float(evaluate(state.theta, state.obs_norm, jax.random.PRNGKey(99))["mean_return"])
    assert int(state.update) == 60 and float(state.obs_norm.count) > 0
    # Measured over 4 seeds: 17-28 % less distance-time to the target after 60 updates.
    assert after > before + 0.15 * abs(before), (before, after)


def test_same_seed_same_result(reacher_setup):
    _, _, update, _, state0 = reacher_setup
    a, _ = _run(update, state0, jax.random.PRNGKey(5), 3)
    b, _ = _run(update, state0, jax.random.PRNGKey(5), 3)
    c, _ = _run(update, state0, jax.random.PRNGKey(6), 3)
    np.testing.assert_array_equal(a.theta, b.theta)
    np.testing.assert_array_equal(a.obs_norm.mean, b.obs_norm.mean)
    assert not np.array_equal(a.theta, c.theta)


def test_faulted_directions_are_filtered():
    # A joint range that some perturbed policies leave within 40 steps (saturated actions).
    env = Reacher(q_limit=1.2)
    pcfg = policies.PolicyConfig(kind="mlp", mlp_hidden=(4,), init_scale=0.0)
    fp = policies.flat(policies.make(pcfg, (8, 11), 8), jax.random.PRNGKey(0))
    used = {}
    for filt in (True, False):
        cfg = es.preset("bgs_sim", n_directions=8, n_repeats=1, horizon=40, sigma=0.3, filter_faults=filt)
        state0 = es.Strategy(cfg).init(None, fp.theta0, 11)
        state, metrics = jax.jit(es.make_update(env, fp, cfg, jnp.ones(8)))(state0, jax.random.PRNGKey(2))
        frac = float(metrics["fault_frac"])
        assert 0 < frac < 1, frac
        assert bool(jnp.all(jnp.isfinite(state.theta)))
        used[filt] = float(metrics["elites_used"])
    # Filtering: elites only from the valid directions; without it all k = 2 are used.
    assert used[True] <= round((1 - frac) * 8) and used[False] == 2


def test_compacted_batch_rollout_equals_the_plain_vmap():
    """es.make_batch_rollout: once at most 1 / fraction of a stage's episodes are still playing, those
    go on in a batch of that size, stage after stage; returns, sparse returns, faults and steps equal the plain vmap's exactly,
    the observation moments to round-off. Perturbations large enough that the episodes fault at different steps
    (11-34 of 40): the second loop runs."""
    env = Reacher(q_limit=0.8)
    fp = policies.flat(policies.cnn((8, 11), 8), jax.random.PRNGKey(0))
    b, horizon = 96, 40
    thetas = fp.theta0 + 0.5 * jax.random.normal(jax.random.PRNGKey(3), (b, fp.dim))
    keys = jax.random.split(jax.random.PRNGKey(4), b)
    norm = policies.ObsNorm.create(11)
    plain = es.make_rollout(env, fp, horizon, jnp.ones(8), 5.0, True)
    # stages of 96, 48, 24, 12 episodes (three halvings)
    assert es.compact_stages(b, 2, 3) == [96, 48, 24, 12] and es.compact_stages(6000) == [6000, 750]
    assert es.compact_stages(90000) == [90000, 11250, 1407]   # a sweep's 15 runs: once more
    compact = es.make_batch_rollout(env, fp, horizon, jnp.ones(8), 5.0, True, min_batch=1, fraction=2, stages=3)
    ref = jax.jit(jax.vmap(plain, in_axes=(0, None, 0)))(thetas, norm, keys)
    out = jax.jit(compact)(thetas, norm, keys)
    steps = np.sort(np.asarray(ref.steps))
    # each stage stops once half of it is left playing; the longest 12 play on in the last one
    assert steps[-(b // 2)] < steps[-(b // 4)] < steps[-(b // 8)] < steps[-1] < horizon, steps
    for name in ("ret", "sparse_ret", "faulted", "steps"):
        np.testing.assert_array_equal(getattr(out, name), getattr(ref, name), err_msg=name)
    # the moments' sums of squares are accumulated by a second compiled loop: equal to round-off
    jax.tree.map(lambda a, r: np.testing.assert_allclose(a, r, rtol=1e-5), out.moments, ref.moments)
    # runs vmapped over lanes (a sweep's seeds x players): each lane compacts its own batch (the
    # lane axis is another compiled program: returns to float round-off)
    lanes = jax.jit(jax.vmap(compact, in_axes=(0, None, 0)))(jnp.stack([thetas, thetas[::-1]]), norm,
                                                              jnp.stack([keys, keys[::-1]]))
    np.testing.assert_array_equal(lanes.steps, np.stack([ref.steps, ref.steps[::-1]]))
    np.testing.assert_array_equal(lanes.faulted, np.stack([ref.faulted, ref.faulted[::-1]]))
    np.testing.assert_allclose(lanes.ret, np.stack([ref.ret, ref.ret[::-1]]), rtol=1e-6)


def test_grouped_first_stage_equals_the_plain_vmap():
    """make_batch_rollout(group=m): runs of m equal thetas (the repeats of one perturbation) step as
    one policy per group in the first stage; the episodes are those of the plain vmap."""
    env = Reacher(q_limit=0.8)
    fp = policies.flat(policies.cnn((8, 11), 8), jax.random.PRNGKey(0))
    b, m, horizon = 96, 4, 40
    distinct = fp.theta0 + 0.5 * jax.random.normal(jax.random.PRNGKey(3), (b // m, fp.dim))
    thetas = jnp.repeat(distinct, m, axis=0)
    keys = jax.random.split(jax.random.PRNGKey(4), b)
    norm = policies.ObsNorm.create(11)
    plain = es.make_rollout(env, fp, horizon, jnp.ones(8), 5.0, True)
    grouped = es.make_batch_rollout(env, fp, horizon, jnp.ones(8), 5.0, True, min_batch=1, fraction=2,
                                    stages=2, group=m)
    ref = jax.jit(jax.vmap(plain, in_axes=(0, None, 0)))(thetas, norm, keys)
    out = jax.jit(grouped)(thetas, norm, keys)
    assert np.sort(np.asarray(ref.steps))[b // 2] < horizon    # the first stage ends before the horizon
    np.testing.assert_array_equal(out.steps, ref.steps)
    np.testing.assert_array_equal(out.faulted, ref.faulted)
    np.testing.assert_allclose(out.ret, ref.ret, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(out.sparse_ret, ref.sparse_ret, rtol=1e-5, atol=1e-6)
    jax.tree.map(lambda a, r: np.testing.assert_allclose(a, r, rtol=1e-5), out.moments, ref.moments)


def test_lanes_update_is_the_vmapped_update_per_lane():
    """es.make_lanes_update: three runs (their own states, seeds and env params: a target offset
    per lane, as players' throw boxes) in one compacted batch of 3 x 8 x 2 x 2 episodes give each
    run the update `jax.vmap(make_update)` gives it."""
    base = Reacher(q_limit=0.8)

    class Shifted(Reacher):
        def __init__(self, offset):
            super().__init__(q_limit=0.8)
            self.offset = offset

        def reset(self, key):
            s = super().reset(key)
            target = s.data["target"] + self.offset
            return s.replace(data={**s.data, "target": target}, obs=s.obs.at[:, :3].add(self.offset))

    fp = policies.flat(policies.cnn((8, 11), 8), jax.random.PRNGKey(0))
    # no fault filter: the faults (at different steps) end episodes early but still move theta
    # learner.speed: compact even this small batch, in both
    cfg = es.preset("bgs_sim", n_directions=8, n_repeats=2, horizon=40, sigma=0.3, step_size=0.05,
                    filter_faults=False, speed=es.ESSpeed(compact_min_batch=1, compact_fraction=2))
    offsets = jnp.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.1], [-0.4, 0.2, 0.0]])
    strategy = es.Strategy(cfg)
    thetas0 = fp.theta0 + 0.1 * jax.random.normal(jax.random.PRNGKey(1), (3, fp.dim))
    states = jax.vmap(lambda th: strategy.init(None, th, 11))(thetas0)
    seed_keys = jax.random.split(jax.random.PRNGKey(2), 3)
    ref_update = jax.jit(jax.vmap(lambda o, s, k: es.make_update(Shifted(o), fp, cfg, jnp.ones(8))(s, k)))
    lanes_update = jax.jit(es.make_lanes_update(base, fp, cfg, jnp.ones(8), env_for=Shifted, lane_params=offsets))
    ref, out = (offsets, states), states
    for _ in range(2):   # the second update starts from merged observation statistics
        ref_state, ref_m = ref_update(ref[0], ref[1], seed_keys)
        out, out_m = lanes_update(out, seed_keys)
        ref = (offsets, ref_state)
    np.testing.assert_array_equal(out_m["episode_steps_max"], ref_m["episode_steps_max"])
    # episodes of different lengths (faults), so the first stage ends before the last episode
    assert float(np.max(ref_m["episode_steps"])) + 5 < float(np.min(ref_m["episode_steps_max"])), ref_m
    np.testing.assert_allclose(out_m["return_mean"], ref_m["return_mean"], rtol=1e-5)
    np.testing.assert_allclose(out.theta, ref_state.theta, rtol=1e-4, atol=1e-6)
    jax.tree.map(lambda a, r: np.testing.assert_allclose(a, r, rtol=1e-4), out.obs_norm, ref_state.obs_norm)
    assert bool(np.all(out_m["step_norm"] > 0)) and not np.allclose(out.obs_norm.mean[0], out.obs_norm.mean[1])


def test_rollouts_step_the_env_without_its_freeze():
    """An env with an absorbing `step` and a `step_unfrozen` (envs.rally.RallyEnv): the rollouts
    take the unfrozen step, and `alive` masking makes the episodes those of the frozen one."""
    class Frozen(Reacher):
        def step(self, state, action):
            nxt = Reacher.step(self, state, action)
            return jax.tree.map(lambda a, b: jnp.where(state.done > 0, b, a), nxt, state)

    class WithUnfrozen(Frozen):
        traced = False

        def step_unfrozen(self, state, action):
            WithUnfrozen.traced = True
            return Reacher.step(self, state, action)

    fp = policies.flat(policies.cnn((8, 11), 8), jax.random.PRNGKey(0))
    thetas = fp.theta0 + 0.1 * jax.random.normal(jax.random.PRNGKey(3), (32, fp.dim))
    keys = jax.random.split(jax.random.PRNGKey(4), 32)
    norm = policies.ObsNorm.create(11)
    out = {}
    for cls in (Frozen, WithUnfrozen):
        roll = es.make_rollout(cls(q_limit=1.0), fp, 40, jnp.ones(8), 5.0, True)
        out[cls] = jax.jit(jax.vmap(roll, in_axes=(0, None, 0)))(thetas, norm, keys)
    assert WithUnfrozen.traced
    assert 0 < float(out[Frozen].faulted.mean()) < 1     # some episodes end early, then step on
    for a, b in zip(jax.tree.leaves(out[WithUnfrozen]), jax.tree.leaves(out[Frozen])):
        np.testing.assert_array_equal(a, b)
