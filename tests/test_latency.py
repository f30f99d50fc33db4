"""Latency draws (seed 000 Table 4) and fractional delay lines."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import latency
from ttjax.errors import InputError


def test_table4_read_as_variance():
    p = latency.load_table()
    np.testing.assert_allclose(p.mean_s * 1e3, [40, 29, 33, 71, 64.5], rtol=1e-6)
    np.testing.assert_allclose((p.std_s * 1e3) ** 2, [8.2, 8.2, 9, 5.7, 11.5], rtol=1e-5)


def test_draws_match_table_and_never_negative():
    p = latency.load_table()
    keys = jax.random.split(jax.random.key(0), 4000)
    d = jax.vmap(lambda k: latency.sample_delays_s(k, p))(keys)
    np.testing.assert_allclose(d.mean(0), p.mean_s, atol=3e-4)
    np.testing.assert_allclose(d.std(0), p.std_s, rtol=0.08)
    wide = latency.LatencyParams(mean_s=jnp.zeros(5), std_s=jnp.full(5, 0.01))
    assert float(jax.vmap(lambda k: latency.sample_delays_s(k, wide))(keys).min()) >= 0.0
    assert float(jnp.abs(latency.sample_delays_s(keys[0], p, enabled=False)).max()) == 0.0


@pytest.mark.parametrize("delay", [0.0, 1.0, 3.0, 2.25, 5.5])
def test_physics_rate_line_delays_by_k_steps(delay):
    signal = jnp.sin(jnp.arange(40, dtype=jnp.float32) * 0.3) + jnp.arange(40) * 0.1
    line = latency.init_line(10, signal[:1])
    out = []
    for t in range(40):
        line = latency.push(line, signal[t:t + 1])
        out.append(float(latency.read(line, jnp.array([delay]))[0]))
    t = np.arange(40)
    expect = np.interp(t - delay, t, np.asarray(signal))
    np.testing.assert_allclose(np.array(out)[8:], expect[8:], atol=1e-5)


def test_held_line_equals_physics_rate_line():
    hold = 3
    cmds = jax.random.normal(jax.random.key(1), (12, 2))
    fine = latency.init_line(20, jnp.zeros(2))
    coarse = latency.init_line(8, jnp.zeros(2))
    delays = jnp.array([4.6, 10.0])
    for k in range(12):
        coarse = latency.push(coarse, cmds[k])
        for j in range(hold):
            fine = latency.push(fine, cmds[k])
            a = latency.read(fine, delays)
            b = latency.read(coarse, delays, since_push=j, hold=hold)
            np.testing.assert_allclose(a, b, atol=1e-6)


def test_bad_table_is_input_error(tmp_path):
    f = tmp_path / "lat.yaml"
    f.write_text("components:\n  ball_observation: {mean_ms: -1, variance_ms2: 1}\n")
    with pytest.raises(InputError, match="ball_observation.mean_ms"):
        latency.load_table(f)
