"""The rally turn runner of `ttjax eval` on the real rally env (chain kinematics, short episodes)."""

import dataclasses

import jax
import numpy as np
import pytest

from ttjax import config, constants, policies
from ttjax import eval as ev


@pytest.fixture(scope="module")
def turns():
    from ttjax.trainers import rally

    cfg = config.from_dict(rally.RallyConfig, {
        "task": "rally", "player": "player3_M0",
        "env": {"episode_steps": 40, "throw_candidates": 4, "kinematics": "chain", "substeps": 1},
        "learner": {"preset": "bgs_sim", "horizon": 40}})
    env = rally.make_env(cfg, cfg.player)
    pol = policies.make(cfg.policy, tuple(env.observation_size), int(env.action_size))
    flat = policies.flat(pol, jax.random.PRNGKey(1))
    runner = ev.make_turn_runner(env, flat, 40, rally.action_scale(env), cfg.policy.obs_clip, True)
    norm = policies.ObsNorm.create(11)
    res = jax.device_get(runner(flat.theta0, norm, jax.random.split(jax.random.PRNGKey(0), 16)))
    return cfg, ev.Outcomes(**{k: np.asarray(v) for k, v in res.items()})


def test_turn_outcomes_are_consistent(turns):
    _, out = turns
    assert len(out) == 16
    assert out.valid.mean() > 0.5           # the player's throws are solvable
    assert np.all(out.returned <= out.hit)  # a return needs a hit
    v = out.valid
    # Throws start on the player's half and the incoming ball bounced on the robot half.
    assert np.all(out.start_xy_m[v, 1] > 0)
    landed = v & np.isfinite(out.in_land_xy_m).all(1)
    assert landed.sum() >= v.sum() // 2
    assert np.all(out.in_land_xy_m[landed, 1] < 0)
    assert np.all(np.abs(out.in_land_xy_m[landed, 0]) <= constants.TABLE_HALF_WIDTH_M + 0.1)
    assert set(np.unique(out.sparse_reward)) <= {-2.0, 0.0, 1.0, 2.0}


def test_rallies_from_env_turns(turns):
    _, out = turns
    r = ev.assemble_rallies(out, np.ones(len(out)), 4, miss_prob=0.1, max_robot_turns=5)
    assert r is not None and len(r.length) == 4 and np.all(r.length >= 1)
    report = ev.rally_report(r, "player3_M0", ev.opponents()["table8"]["player3"])
    assert report["table8"]["n"] == 4 and "normalized_vs_table8" in report
