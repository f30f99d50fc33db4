"""BGS/ARS core: perturbation geometry, ranking semantics, the update rule, convergence."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax.learners import ars, bgs, es


def test_orthogonal_within_block_and_chi_norms():
    d, n = 64, 150  # blocks of 64, 64, 22 rows
    deltas = np.asarray(es.orthogonal_directions(jax.random.PRNGKey(0), n, d))
    assert deltas.shape == (n, d)
    unit = deltas / np.linalg.norm(deltas, axis=1, keepdims=True)
    for lo, hi in ((0, 64), (64, 128), (128, 150)):
        gram = unit[lo:hi] @ unit[lo:hi].T
        np.testing.assert_allclose(gram, np.eye(hi - lo), atol=2e-5)
    # Across blocks the directions are independent, not orthogonal.
    assert np.abs(unit[:64] @ unit[64:128].T).max() > 0.2


def test_tall_blocks_by_cholesky_qr_are_the_householder_q():
    """d >= 2 b: the block's Q comes from CholeskyQR2; it is the sign-fixed Householder Q of the
    same Gaussian (so the same Haar directions), orthonormal to float round-off."""
    d, n = 300, 120
    deltas = np.asarray(es.orthogonal_directions(jax.random.PRNGKey(3), n, d))
    unit = deltas / np.linalg.norm(deltas, axis=1, keepdims=True)
    np.testing.assert_allclose(unit @ unit.T, np.eye(n), atol=2e-5)
    g = jax.random.normal(jax.random.split(jax.random.split(jax.random.PRNGKey(3))[0], 1)[0], (d, n))
    q, r = np.linalg.qr(np.asarray(g, np.float64))
    q = q * np.sign(np.diag(r))[None, :]
    np.testing.assert_allclose(unit, q.T, atol=1e-5)


def test_direction_norms_have_gaussian_moments():
    d, n, draws = 32, 96, 40
    keys = jax.random.split(jax.random.PRNGKey(1), draws)
    deltas = np.asarray(jax.vmap(lambda k: es.orthogonal_directions(k, n, d))(keys)).reshape(-1, d)
    sq = (deltas ** 2).sum(1)
    # ||delta||^2 ~ chi^2_d: variance 2d, so the mean of 3840 draws has std sqrt(2d / 3840)
    # ~ 0.13; 5 standard errors leave a false-failure rate below 1e-6.
    tol = 5 * math.sqrt(2 * d / sq.size)
    assert abs(sq.mean() - d) < tol, (sq.mean(), tol)
    # Without the chi rescale every norm would be exactly 1 (sigma shrunk by sqrt(d)).
    assert sq.std() > 0.5 * math.sqrt(2 * d)
    # Each coordinate is N(0, 1) marginally: its mean over 3840 draws within 5 / sqrt(3840).
    assert np.abs(deltas.mean(0)).max() < 5 / math.sqrt(deltas.shape[0])


# Hand-made repeat-averaged rewards of 4 directions; the elite pairs differ per ranking:
#   R+ - R-      = [-3, 4, -0.5, -0.6]  -> diff picks {1, 2}
#   |R+ - R-|    = [ 3, 4,  0.5,  0.6]  -> abs_diff picks {1, 0}
#   max(R+, R-)  = [3.5, 5, 0.5, 3.6]   -> max picks {1, 3}
R_PLUS = jnp.array([0.5, 5.0, 0.0, 3.0])
R_MINUS = jnp.array([3.5, 1.0, 0.5, 3.6])


@pytest.mark.parametrize("ranking,expected", [("abs_diff", {0, 1}), ("diff", {1, 2}), ("max", {1, 3})])
def test_ranking_picks_expected_elites(ranking, expected):
    info = es.es_step(jnp.eye(4), R_PLUS, R_MINUS, jnp.ones(4, bool), step_size=1.0, n_elites=2,
                      ranking=ranking)
    assert set(np.asarray(info.elites).tolist()) == expected


def test_update_rule_and_fault_filtering():
    alpha = 0.1
    info = es.es_step(jnp.eye(4), R_PLUS, R_MINUS, jnp.ones(4, bool), step_size=alpha, n_elites=2,
                      ranking="abs_diff")
    elite_rewards = np.array([0.5, 5.0, 3.5, 1.0])  # R+ and R- of elites 0 and 1
    sigma_r = elite_rewards.std()
    expected = np.zeros(4)
    expected[0], expected[1] = alpha / (2 * sigma_r) * -3.0, alpha / (2 * sigma_r) * 4.0
    np.testing.assert_allclose(np.asarray(info.step), expected, rtol=1e-5)
    # Direction 1 faulted: it is dropped; the next best by |R+ - R-| (direction 3) replaces it.
    valid = jnp.array([True, False, True, True])
    info = es.es_step(jnp.eye(4), R_PLUS, R_MINUS, valid, step_size=alpha, n_elites=2, ranking="abs_diff")
    assert set(np.asarray(info.elites).tolist()) == {0, 3} and float(info.step[1]) == 0.0
    # Only one valid direction: k counts the valid elites only; a NaN reward is a fault too.
    r_plus_nan = R_PLUS.at[3].set(jnp.nan)
    info = es.es_step(jnp.eye(4), r_plus_nan, R_MINUS, jnp.array([True, False, False, True]),
                      step_size=alpha, n_elites=2, ranking="abs_diff")
    assert float(info.n_used) == 1.0 and np.isfinite(np.asarray(info.step)).all()
    assert np.nonzero(np.asarray(info.step))[0].tolist() == [0]


def _quadratic_run(strategy, d, iters, key):
    optimum = jnp.linspace(-1.0, 1.0, d)

    def f(theta):
        return -jnp.sum((theta - optimum) ** 2, axis=-1)

    def body(state, k):
        state, pert = strategy.ask(state, k)
        # repeats average noisy evaluations: the noise is part of the objective being tested
        noise = 0.01 * jax.random.normal(jax.random.fold_in(k, 1), (2,) + pert.shape[:1])
        state = strategy.tell(state, f(state.theta + pert) + noise[0], f(state.theta - pert) + noise[1])
        return state, jnp.linalg.norm(state.theta - optimum)

    state = strategy.init(key, jnp.zeros(d))
    _, dist = jax.jit(lambda s: jax.lax.scan(body, s, jax.random.split(key, iters)))(state)
    return float(jnp.linalg.norm(optimum)), np.asarray(dist)


@pytest.mark.parametrize("ranking", ["abs_diff", "diff"])
def test_bgs_converges_on_quadratic(ranking):
    d = 12
    strategy = bgs.BGS("bgs_sim", n_directions=24, step_size=0.02, sigma=0.05, ranking=ranking)
    start, dist = _quadratic_run(strategy, d, 400, jax.random.PRNGKey(3))
    # The sigma_R-normalized step has length ~ alpha * sqrt(d) near the optimum, so BGS
    # settles within a small ball: 5 % of the starting distance.
    assert dist[-50:].max() < 0.05 * start, (start, dist[-50:].max())


def test_ars_is_iid_max_ranked_and_improves():
    strategy = ars.ARS(n_directions=24, step_size=0.02, sigma=0.05)
    assert strategy.cfg.ranking == "max" and not strategy.cfg.orthogonal
    start, dist = _quadratic_run(strategy, 12, 200, jax.random.PRNGKey(4))
    assert dist[-1] < 0.5 * start


def test_presets_are_table3():
    sim, real = es.preset("bgs_sim"), es.preset("bgs_real")
    assert (sim.n_directions, sim.n_repeats, sim.n_elites, sim.horizon) == (200, 15, 60, 200)
    assert (real.n_directions, real.n_repeats, real.n_elites) == (5, 3, 3)
    assert sim.step_size == real.step_size == 0.00375 and sim.sigma == real.sigma == 0.025
    assert sim.env_steps_per_update == 1_200_000
