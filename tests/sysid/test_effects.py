"""The measurement model's sensing candidates: the sensor frame maps the ball's world positions as
its effect says (here sensor_strain: sensed = scale (I + E) R p, E symmetric and traceless)."""

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import ball
from ttjax.sysid import effects as E


def test_sensor_strain_maps_world_positions_through_a_traceless_symmetric_strain():
    model, params = ball.isr_model()
    spec = E.superset_model(model, 0.004, 0.3)
    shared0, fixed = E.base_vectors(params, float(ball.gao_model()[1].magnus_km))
    predict = jax.jit(E.make_predict(spec, fixed))
    local = np.zeros(E.N_LOCAL, np.float32)
    local[E.LOCAL_INDEX["pos0_m"]] = [0.1, 1.2, 1.0]
    local[E.LOCAL_INDEX["vel0_mps"]] = [0.2, -4.0, 0.5]
    t = jnp.linspace(0.0, 0.25, 20)
    world, _, _ = predict(jnp.asarray(shared0), jnp.asarray(local), t)

    strain = np.array([0.01, 0.03, -0.004, 0.002, 0.01], np.float32)
    shared = shared0.copy()
    shared[E.SHARED_INDEX["sensor_strain"]] = strain
    shared[E.SHARED_INDEX["sensor_scale"]] = 1.02
    sensed, _, _ = predict(jnp.asarray(shared), jnp.asarray(local), t)

    e = np.array([[strain[0], strain[2], strain[3]], [strain[2], strain[1], strain[4]],
                  [strain[3], strain[4], -strain[0] - strain[1]]])
    np.testing.assert_allclose(np.asarray(sensed), 1.02 * np.asarray(world) @ (np.eye(3) + e), atol=2e-6)
    assert "sensor_strain" in E.EFFECTS and set(E.EFFECTS["sensor_strain"].slots) == {"sensor_scale", "sensor_strain"}


def test_a_sensing_effect_fitted_at_a_bound_of_its_range_is_a_stand_in():
    """loop._at_bound: a calibration fitted at the library's limit (a 5 % strain) is not taken as
    found; a flight or contact law at a bound (restitution 1.0) can be the answer and is not judged."""
    from types import SimpleNamespace

    from ttjax.sysid import loop

    lo, hi, _, _ = E.bounds()
    problem = SimpleNamespace(lo=lo, hi=hi)
    shared, _ = E.base_vectors(ball.isr_model()[1], 0.004)
    inside = shared.copy()
    inside[E.SHARED_INDEX["sensor_strain"]] = [0.0, 0.03, 0.0, 0.0, -0.02]
    at_edge = inside.copy()
    at_edge[E.SHARED_INDEX["sensor_strain"].start + 2] = 0.0499
    assert not loop._at_bound(problem, SimpleNamespace(shared=inside), "sensor_strain")
    assert loop._at_bound(problem, SimpleNamespace(shared=at_edge), "sensor_strain")
    wide = shared.copy()
    wide[E.SHARED_INDEX["sensor_scale"]] = 1.249
    assert loop._at_bound(problem, SimpleNamespace(shared=wide), "sensor_scale")
    lively = shared.copy()
    lively[E.SHARED_INDEX["table_restitution"]] = 1.0
    assert not loop._at_bound(problem, SimpleNamespace(shared=lively), "table_restitution")
