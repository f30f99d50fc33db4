"""Throw samplers: >= 99 % of throws land in their landing box with a launch velocity inside
their ranges, simulated by ttjax.ball at the env's physics step; recorded states load."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import ball, samplers
from ttjax.errors import InputError

N = 400
ENV_DT_S = 1.0 / 225.0
HORIZON = 600   # 2.7 s: longer than any table throw's flight


@pytest.fixture(scope="module")
def solver():
    model, params = ball.isr_model()
    draw = jax.jit(lambda keys, boxes: jax.vmap(lambda k: samplers.sample_throw(k, boxes, model, params))(keys))

    def land(p, v):
        _, ev = ball.rollout(model, params, ball.BallState(p, v, jnp.zeros(3)), HORIZON, ENV_DT_S)
        i = jnp.argmax(ev.table_bounce)
        early = jnp.arange(HORIZON) < i
        clean = ev.table_bounce.any() & ~(ev.net_hit & early).any() & ~(ev.floor_hit & early).any()
        return ev.table_bounce_pos[i, :2], clean

    return draw, jax.jit(jax.vmap(land))


@pytest.mark.parametrize("name", ["s2r_oracle", "large", "player3_D2"])
def test_throws_land_where_their_distribution_says(solver, name):
    draw, land = solver
    boxes = samplers.distribution(name)
    th = draw(jax.random.split(jax.random.key(7), N), boxes)
    landed, clean = land(th.pos_m, th.vel_mps)
    b = jax.tree_util.tree_map(lambda a: np.asarray(a)[np.asarray(th.component)], boxes)
    v = np.asarray(th.vel_mps)
    lp = np.asarray(landed)
    ok = (np.asarray(th.valid) & np.asarray(clean)
          & np.all((lp >= b.land_lo_m) & (lp <= b.land_hi_m), axis=1)
          & np.all((np.asarray(th.pos_m) >= b.start_lo_m) & (np.asarray(th.pos_m) <= b.start_hi_m), axis=1)
          & (np.abs(v[:, 0]) <= b.vx_max_mps + 1e-4)
          & (-v[:, 1] >= b.speed_y_lo_mps - 1e-4) & (-v[:, 1] <= b.speed_y_hi_mps + 1e-4)
          & (v[:, 2] >= b.vz_lo_mps - 1e-4) & (v[:, 2] <= b.vz_hi_mps + 1e-4))
    assert ok.mean() >= 0.99, (name, ok.mean())
    if boxes.n_components > 1:  # every round of the mixture is drawn
        assert len(np.unique(np.asarray(th.component))) == boxes.n_components


def test_every_table_distribution_loads():
    for name in samplers.names():
        assert samplers.distribution(name).n_components >= 1
    with pytest.raises(InputError, match="unknown ball distribution"):
        samplers.distribution("player9_M0")


def test_recorded_throws_come_to_the_robot(shared_data):
    rec = samplers.load_recorded(shared_data / "real" / "deepmind_ball_states")
    assert rec.pos_m.shape[0] == 2704 + 11999
    assert bool(jnp.all(rec.vel_mps[:, 1] < 0))
    th = jax.vmap(lambda k: samplers.sample_recorded(k, rec))(jax.random.split(jax.random.key(0), 64))
    assert bool(jnp.all(th.vel_mps[:, 1] < 0)) and bool(jnp.all(th.valid))


def test_bad_recorded_file_is_input_error(tmp_path):
    f = tmp_path / "s.json"
    f.write_text('[{"id": 1, "pos_x": 0}]')
    with pytest.raises(InputError, match="lacks"):
        samplers.load_recorded(f)
