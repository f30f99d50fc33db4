"""A checkpoint loads without building an env (issue 38): the policy is rebuilt from the run's config
and its env class's `spaces()`."""

from pathlib import Path

import jax
import numpy as np

from ttjax import config
from ttjax.trainers import rally
from ttjax.trainers._rally import envs as rally_envs

RUN = Path(__file__).resolve().parents[1] / "experiments" / "results" / "h200_bgs_warm_24700"


def test_the_shipped_policy_loads_without_an_env(monkeypatch):
    def no_env(*a, **k):
        raise AssertionError("load_policy built an env")

    monkeypatch.setattr(rally_envs, "make_env", no_env)
    params, cfg, norm = rally.load_policy(RUN)
    theta = jax.flatten_util.ravel_pytree(params)[0]
    assert theta.shape == (976,) and np.all(np.isfinite(np.asarray(theta)))
    assert cfg["policy"]["kind"] == "cnn"
    assert norm.mean.shape == (rally.policy_spaces(config.from_dict(rally.RallyConfig, cfg))[0][-1],)
    assert float(norm.count) > 0 and np.asarray(norm.mean).std() > 0     # trained statistics, not an init
