"""report.common_spin: a sidespin the fitted spins share, and the cross wind that would look the same."""

import numpy as np

from ttjax.sysid import report

KM, KD = 0.0036, 0.141          # Magnus k_M (1/rad) and drag Kd (1/m) of the Gao / i-S2R presets


def _throws(n, heading_spread_rad, spin_z_mean, seed=0):
    rng = np.random.default_rng(seed)
    heading = -np.pi / 2 + heading_spread_rad * rng.standard_normal(n)       # along -y
    vel = np.stack([5.0 * np.cos(heading), 5.0 * np.sin(heading), np.full(n, 1.0)], 1)
    spin = np.stack([60.0 * rng.standard_normal(n), 8.0 * rng.standard_normal(n),
                     spin_z_mean + 15.0 * rng.standard_normal(n)], 1)
    return spin, vel


def test_a_common_sidespin_of_throws_flying_one_way_is_named_with_its_equivalent_wind():
    spin, vel = _throws(40, np.radians(3), 13.4)
    out = report.common_spin(spin, vel, KM, KD)
    wind = np.asarray(out["equivalent_cross_wind_mps"])
    # positive spin about z turns a ball flying along -y towards +x: so does a wind along +x
    expected = KM * spin[:, 2].mean() / KD * np.mean(np.hypot(vel[:, 0], vel[:, 1]) / np.linalg.norm(vel, axis=1))
    assert wind[0] > 0 and abs(wind[0] - expected) < 0.02 and abs(wind[1]) < 0.03 and wind[2] == 0.0, wind
    assert "cannot be told apart" in out["note"] and out["heading_spread_deg"] < 5


def test_no_note_without_a_common_sidespin_or_when_the_throws_fly_many_ways():
    spin, vel = _throws(40, np.radians(3), 0.0)
    assert "note" not in report.common_spin(spin, vel, KM, KD)
    spin, vel = _throws(40, np.radians(60), 13.4)
    out = report.common_spin(spin, vel, KM, KD)
    assert "note" not in out and out["heading_spread_deg"] > report.HEADING_SPREAD_DEG


def test_bounce_tilts_that_follow_the_incoming_ball_are_told_from_a_scatter():
    """report._r2_on: tilts that an affine function of the initial velocity gives score near 1 (a law the
    library lacks), a scatter near 0."""
    rng = np.random.default_rng(3)
    vel = rng.normal([0.0, -4.5, 1.0], [0.3, 0.4, 0.2], (60, 3))
    law = np.stack([0.02 * (vel[:, 1] + 4.5), -0.01 * vel[:, 0]], 1) + rng.normal(0, 1e-4, (60, 2))
    scatter = rng.normal(0.0, 0.015, (60, 2))
    assert min(report._r2_on(law, vel)) > 0.95
    assert max(report._r2_on(scatter, vel)) < 0.2


def test_a_fitted_quantity_on_its_bound_is_listed():
    """A per-trajectory spin whose parameter sits at the +1500 rad/s box flies just under the 1,000 rad/s bound
    (effects.bounded_spin) and is named with its count; a spin inside is not, and a quantity that is not free
    (the drag's bound under no drag effect) is not judged; a shared value within 2 % of its range from a bound is."""
    import types

    from ttjax.sysid import effects as E
    from ttjax.sysid import report

    local = np.zeros((3, E.N_LOCAL), np.float32)
    spin = E.LOCAL_INDEX["spin0_radps"]
    local[1, spin.start] = 1500.0
    local[2, spin.start + 1] = 900.0
    ev = types.SimpleNamespace(effects=("magnus_spin",), shared=np.zeros(E.N_SHARED, np.float32), local=local)
    assert report.on_bounds(ev) == [{"quantity": "spin0_radps", "scope": "per trajectory", "bounds": [0.0, 1000.0],
                                     "components": "magnitude", "count": 1}]
    local[1, spin.start] = 0.0
    assert report.on_bounds(ev) == []
    e = E.SHARED_INDEX["table_restitution"]
    ev.effects = ("magnus_spin", "table_restitution")
    ev.shared[e] = 0.985
    assert [b["quantity"] for b in report.on_bounds(ev)] == ["table_restitution"]
    ev.shared[e] = 0.95
    assert report.on_bounds(ev) == []


def test_the_spin_map_is_the_identity_below_its_knee_and_bounded_above():
    """effects.bounded_spin: spins under 800 rad/s are their parameter's bits, above it the magnitude stays under
    the 1,000 rad/s bound, smoothly; unbounded_spin inverts it."""
    import jax.numpy as jnp

    from ttjax.sysid import effects as E

    u = np.array([[100.0, -300.0, 50.0], [700.0, 300.0, 0.0], [900.0, 0.0, 0.0], [0.0, 3000.0, -3000.0]], np.float32)
    w = np.asarray(E.bounded_spin(jnp.asarray(u)))
    assert np.array_equal(w[:2], u[:2])
    mag = np.linalg.norm(w, axis=1)
    assert 800 < mag[2] < 900 and 999 < mag[3] <= 1000 * (1 + 1e-6)           # float32 tanh reaches 1
    assert np.allclose(np.cross(w, u), 0.0, atol=1e-2)                      # the direction is kept
    assert np.allclose(E.unbounded_spin(w[:3]), u[:3], rtol=1e-4)
    eps = 0.05                                                                # slope 1 on both sides of the knee
    s = np.array([[800.0 - eps, 0, 0], [800.0 + eps, 0, 0]])
    assert abs(np.diff(np.asarray(E.bounded_spin(jnp.asarray(s)))[:, 0])[0] / (2 * eps) - 1.0) < 1e-3


def test_a_model_file_records_no_machine_folder(tmp_path, monkeypatch):
    """ball_model.json's source names the data file relative to the working directory, or by its name alone."""
    from ttjax.sysid import report

    monkeypatch.chdir(tmp_path)
    assert report._portable(str(tmp_path / "rec" / "ball.csv")) == "rec/ball.csv"
    assert report._portable("/elsewhere/ball.csv") == "ball.csv"
    assert report._portable("data/rig_a.csv") == "data/rig_a.csv"
