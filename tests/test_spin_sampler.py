"""Player-throw spin (ttjax.samplers, ttjax/data/spin_tables.yaml): draws follow the stored DeepMind
summary, throws carry them (and, long tier, land where aimed under a Magnus model), 'none' is no spin, bad
tables are InputErrors (the no-spin throws themselves: tests/test_samplers.py)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml
from scipy import stats

from ttjax import ball, samplers
from ttjax.errors import InputError

SLOW = pytest.mark.skipif(os.environ.get("TTJAX_SLOW_TESTS") != "1", reason="long tier: make test-all")


def test_spin_draws_follow_the_table():
    table = samplers.load_spin_tables()
    for name in ("deepmind_rallies", "deepmind_serves"):
        d = table["distributions"][name]
        w = np.asarray(samplers.sample_spin(jax.random.key(3), samplers.spin_distribution(name), (4000,)))
        q = np.asarray([d["quantiles_radps"][c] for c in "xyz"]).T            # (L, 3)
        lv = np.asarray(table["levels"])
        for level in (0.1, 0.5, 0.9):
            i = int(np.flatnonzero(np.isclose(lv, level))[0])
            np.testing.assert_allclose(np.quantile(w, level, axis=0), q[i], atol=0.08 * (q[-2] - q[1]).max())
        assert np.all(w >= q[0] - 1e-3) and np.all(w <= q[-1] + 1e-3)
        scores = stats.norm.ppf(stats.rankdata(w, axis=0) / (len(w) + 1))
        np.testing.assert_allclose(np.corrcoef(scores.T), d["normal_score_correlation"], atol=0.05)
    # rally balls come with topspin on average (w_x > 0 for a ball going to the robot, -y)
    assert table["distributions"]["deepmind_rallies"]["mean_radps"][0] > 20


def test_throws_carry_spin():
    model, params = ball.gao_model()                     # Magnus on: the solve must aim the spinning ball
    boxes = samplers.distribution("s2r_oracle")
    spin = samplers.spin_distribution(samplers.player_spin("s2r_oracle"))
    assert samplers.player_spin("player3_D2") == "deepmind_rallies"
    th = jax.jit(jax.vmap(lambda k: samplers.sample_throw(k, boxes, model, params, spin=spin)))(
        jax.random.split(jax.random.key(5), 32))
    valid = np.asarray(th.valid)
    assert valid.mean() >= 0.9                           # valid: the Magnus-aware solve met its aim within 2 mm
    w = np.asarray(th.spin_radps)[valid]
    assert np.all(np.linalg.norm(w, axis=1) > 0) and np.std(w[:, 0]) > 5 and np.mean(w[:, 0]) > 0


@SLOW
def test_spinning_throws_land_where_aimed():
    model, params = ball.gao_model()
    boxes = samplers.distribution("s2r_oracle")
    spin = samplers.spin_distribution("deepmind_rallies")

    @jax.jit
    def draw(keys):
        th = jax.vmap(lambda k: samplers.sample_throw(k, boxes, model, params, spin=spin))(keys)
        s0 = ball.BallState(th.pos_m, th.vel_mps, th.spin_radps)
        _, ev = jax.vmap(lambda s: ball.rollout(model, params, s, 300, 1 / 225))(s0)   # 1.3 s: past every landing
        return th, ev.table_bounce, ev.table_bounce_pos

    th, bounce, bounce_pos = draw(jax.random.split(jax.random.key(5), 48))
    first = np.argmax(np.asarray(bounce), axis=1)
    landed = np.asarray(bounce_pos)[np.arange(48), first, :2]
    ok = np.asarray(th.valid)
    assert np.median(np.linalg.norm(landed[ok] - np.asarray(th.land_target_m)[ok], axis=1)) < 0.01


def test_bad_spin_tables_are_input_errors(tmp_path):
    assert samplers.spin_distribution("none") is None
    with pytest.raises(InputError, match="unknown spin distribution"):
        samplers.spin_distribution("player9")
    doc = samplers.load_spin_tables()
    doc = {"levels": doc["levels"], "distributions": {"x": {"quantiles_radps": {"x": [1.0], "y": [], "z": []}}}}
    f = tmp_path / "spin.yaml"
    f.write_text(yaml.safe_dump(doc))
    with pytest.raises(InputError, match="quantiles_radps"):
        samplers.load_spin_tables(f)
