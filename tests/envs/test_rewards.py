"""Reward definitions on hand-made step facts: the approach pays before the hit, standing still is
not paid the episodic terms, the style term waits for the return time (no env, no compile of it).
"""

import jax.numpy as jnp
import numpy as np
import pytest

from envs import rewards

DT = 1 / 75
I = {t: i for i, t in enumerate(rewards.TERMS)}


@pytest.fixture(scope="module")
def spec():
    return rewards.load_spec("sim")


def _facts(dist, hit=False, q=None, past=False):
    z, f = jnp.zeros(()), jnp.zeros((), bool)
    q = jnp.zeros(8) if q is None else q
    return rewards.StepFacts(paddle_hit=jnp.asarray(hit), net_cross_out=f, net_cross_height_m=z,
                             bounce_opponent=f, bounce_pos_m=jnp.zeros(3), ball_past_robot=jnp.asarray(past),
                             paddle_into_table=f, paddle_over_table=f, paddle_height_m=jnp.ones(()),
                             paddle_ball_dist_m=jnp.asarray(dist, jnp.float32), fault=f, q=q,
                             qd_cmd=jnp.zeros(8), qd_cmd_prev=jnp.zeros(8), qd_cmd_prev2=jnp.zeros(8))


def _run(spec, facts_seq, done_last=True):
    acc, terms = rewards.RewardAccum.zeros(), []
    ones, zeros = jnp.ones(8), jnp.zeros(8)
    for i, f in enumerate(facts_seq):
        done = jnp.asarray(done_last and i == len(facts_seq) - 1)
        _, t, _, acc = rewards.step_rewards(spec, acc, f, done, zeros, ones, zeros, ones, ones, DT)
        terms.append(np.asarray(t))
    return np.stack(terms), acc


def test_approach_pays_before_the_hit_and_sums_to_one_at_it(spec):
    r = spec.approach_radius_m
    terms, acc = _run(spec, [_facts(2 * r), _facts(0.5 * r), _facts(0.8 * r), _facts(0.1 * r, hit=True)],
                      done_last=False)
    st = terms[:, I["state_transition"]]
    a = spec.approach_share
    np.testing.assert_allclose(st, [0.0, 0.5 * a, 0.0, 1 - 0.5 * a], atol=1e-6)   # running best, topped up at the hit
    assert float(acc.approach) == 1.0 and int(acc.phase) == rewards.HIT


def test_episodic_terms_pay_only_the_ladder_progress(spec):
    far, _ = _run(spec, [_facts(10.0)] * 5)
    miss, _ = _run(spec, [_facts(10.0)] * 4 + [_facts(0.0)])
    hit, _ = _run(spec, [_facts(10.0)] * 4 + [_facts(0.0, hit=True)])
    for t in ("episodic_jerk", "episodic_accel", "episodic_velocity", "episodic_joint_angle"):
        assert far[-1, I[t]] == 0.0
        assert miss[-1, I[t]] == pytest.approx(spec.approach_share / 3)
        assert hit[-1, I[t]] == pytest.approx(1 / 3)


def test_a_hit_pays_more_than_the_smoothest_near_miss(spec):
    w = np.asarray(spec.weights)
    miss, _ = _run(spec, [_facts(10.0)] * 4 + [_facts(0.0)])
    hit, _ = _run(spec, [_facts(10.0)] * 4 + [_facts(0.0, hit=True)])
    assert (hit @ w).sum() - (miss @ w).sum() > 0.5


def test_style_waits_for_the_return_time(spec):
    n_grace = int(round(spec.home_return_s / DT)) - 1   # steps surely inside the return time
    away = jnp.full(8, 2.0)
    terms, _ = _run(spec, [_facts(0.0, hit=True, q=away)] + [_facts(1.0, q=away)] * (n_grace + 3))
    style = terms[:, I["style"]]
    assert np.all(style[:n_grace] == 0.0) and np.all(style[-2:] == -1.0)
