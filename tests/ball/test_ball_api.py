"""ttjax.ball API: vmap equals a loop, grad equals finite differences, validate, save/load,
registered flight terms with extra parameters, and the `ttjax ball` CLI."""

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import ball
from ttjax.cli import main
from ttjax.errors import InputError

THROWS_P0 = np.array([[0.0, 1.2, 0.3], [0.4, 1.0, 0.25], [-0.3, 1.3, 0.35]], np.float32)
THROWS_V0 = np.array([[0.0, -5.0, 1.0], [-0.8, -6.0, 0.8], [0.5, -4.0, 1.5]], np.float32)
THROWS_W0 = np.array([[0, 0, 0], [-60.0, 10.0, 0], [80.0, 0, 30.0]], np.float32)


@pytest.fixture(scope="module")
def gao():
    """Gao's terms and Coulomb bounce; the i-S2R update keeps the compiles of these tests short."""
    model, params = ball.gao_model()
    return model.replace(dt_s=0.004, integrator="isr"), params


def test_vmap_batch_equals_per_ball_loop(gao):
    model, params = gao
    one = jax.jit(lambda s: ball.rollout(model, params, s, 150))
    many = jax.jit(jax.vmap(lambda s: ball.rollout(model, params, s, 150)))
    states, events = many(ball.BallState.make(THROWS_P0, THROWS_V0, THROWS_W0))
    assert bool(events.table_bounce.any(axis=1).all()) and bool(events.net_cross.any(axis=1).all())
    for i in range(len(THROWS_P0)):
        s_i, e_i = one(ball.BallState.make(THROWS_P0[i], THROWS_V0[i], THROWS_W0[i]))
        np.testing.assert_allclose(states.pos[i], s_i.pos, rtol=1e-6, atol=1e-6)
        np.testing.assert_allclose(states.spin[i], s_i.spin, rtol=1e-6, atol=1e-5)
        np.testing.assert_array_equal(events.table_bounce[i], e_i.table_bounce)


def test_grad_through_a_flight_with_a_bounce_matches_finite_differences(gao):
    """d(final position . w)/d(v0, Kd) over 0.6 s that includes a Coulomb table bounce."""
    model, params = gao
    weights = jnp.array([0.3, 1.0, -0.7])

    def final(v0, kd):
        p = params.replace(drag_kd_per_m=kd)
        s0 = ball.BallState.make(THROWS_P0[1], v0, THROWS_W0[1])
        states, events = ball.rollout(model, p, s0, 150)
        return jnp.dot(states.pos[-1], weights), events.table_bounce.any()

    # One compile: the finite differences reuse the value half of value_and_grad.
    value_and_grad = jax.jit(jax.value_and_grad(final, argnums=(0, 1), has_aux=True))

    def loss(v0, kd):
        return float(value_and_grad(v0, kd)[0][0])

    v0, kd = jnp.asarray(THROWS_V0[1]), params.drag_kd_per_m
    (_, bounced), (g_v, g_kd) = value_and_grad(v0, kd)
    assert bool(bounced)
    # Central differences in float32: the loss (~1 m) carries ~1e-6 m of rounding, so steps of
    # 1e-2 m/s and 2e-3 1/m keep that noise near 1e-4 of the slopes (O(h^2) truncation is smaller).
    h_v = 1e-2
    fd_v = np.array([(loss(v0.at[j].add(h_v), kd) - loss(v0.at[j].add(-h_v), kd)) / (2 * h_v) for j in range(3)])
    h_kd = 2e-3
    fd_kd = (loss(v0, kd + h_kd) - loss(v0, kd - h_kd)) / (2 * h_kd)
    np.testing.assert_allclose(g_v, fd_v, rtol=2e-3, atol=2e-4)
    assert float(g_kd) == pytest.approx(float(fd_kd), rel=2e-3)


@pytest.mark.parametrize("field,value", [
    ("mass_kg", 0.0), ("mass_kg", -0.0027), ("radius_m", -0.02), ("table_restitution", 1.2),
    ("paddle_restitution", -0.1), ("table_friction", -0.5), ("drag_kd_per_m", -0.1),
    ("gravity_mps2", float("nan")), ("net_restitution", float("inf")), ("spin_decay_per_s", -1.0),
])
def test_validate_refuses_impossible_params(field, value):
    _, params = ball.isr_model()
    ball.validate(params)
    with pytest.raises(InputError, match=field):
        ball.validate(params.replace(**{field: jnp.float32(value)}))


def test_unroll_impacts_is_a_speed_switch_only(gao):
    """BallModel.unroll_impacts (the rally env's speed.unroll_impacts) unrolls the step's loop over
    its contacts: the same trajectory and events."""
    model, params = gao
    s0 = ball.BallState.make(THROWS_P0, THROWS_V0, THROWS_W0)
    run = lambda m: jax.jit(jax.vmap(lambda s: ball.rollout(m, params, s, 150)))(s0)   # noqa: E731
    (states, events), (states_u, events_u) = run(model), run(model.replace(unroll_impacts=True))
    assert bool(events.table_bounce.any(axis=1).all())
    np.testing.assert_allclose(states_u.pos, states.pos, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(states_u.spin, states.spin, rtol=1e-6, atol=1e-5)
    np.testing.assert_array_equal(events_u.table_bounce, events.table_bounce)


def test_save_load_round_trip_and_bad_files(tmp_path):
    model, params = ball.gao_model()
    model = model.replace(post_contact_integrator="rk2")
    path = tmp_path / "gao.json"
    ball.save_model(path, model, params, source="seed 001")
    model2, params2 = ball.load_model(path)
    assert model2 == model
    for k, v in vars(params).items():
        if k != "extra":
            np.testing.assert_array_equal(v, getattr(params2, k))
    doc = json.loads(path.read_text())
    assert doc["source"] == "seed 001"
    assert "unroll_impacts" not in doc["model"]          # a speed switch, not part of the model

    def bad(mutate, field):
        d = json.loads(path.read_text())
        mutate(d)
        p = tmp_path / "bad.json"
        p.write_text(json.dumps(d, indent=2))
        with pytest.raises(InputError) as err:
            ball.load_model(p)
        msg = str(err.value)
        assert str(p) in msg and field in msg, msg
        assert "\n" not in msg

    bad(lambda d: d["params"].update(table_restitution=1.5), "table_restitution")
    bad(lambda d: d["params"].pop("mass_kg"), "params.mass_kg")
    bad(lambda d: d["params"].update(wind_mps=[0, 1]), "params.wind_mps")
    bad(lambda d: d["model"].update(flight_terms=["gravity", "antigravity"]), "model.flight_terms")
    bad(lambda d: d["model"].update(integrator="euler"), "model.integrator")
    bad(lambda d: d["model"].update(post_contact_integrator="euler"), "model.post_contact_integrator")
    bad(lambda d: d["params"].update(radius_m="big"), "params.radius_m")
    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "ttjax.ball/1",\n  "model": }')
    with pytest.raises(InputError, match=r"broken.json:2"):
        ball.load_model(broken)
    with pytest.raises(InputError, match="cannot read"):
        ball.load_model(tmp_path / "missing.json")


def _updraft(params, state):
    """A test-only candidate effect: a constant vertical lift from params.extra."""
    return (jnp.zeros_like(state.vel).at[..., 2].set(params.extra["updraft_mps2"]),
            jnp.zeros_like(state.spin))


def test_registered_flight_term_with_extra_param(tmp_path):
    ball.register_flight_term("test_updraft", _updraft)
    ball.register_flight_term("test_updraft", _updraft)  # same function again is fine
    with pytest.raises(ValueError):
        ball.register_flight_term("test_updraft", lambda p, s: _updraft(p, s))
    model, params = ball.isr_model()
    model = model.replace(flight_terms=("gravity", "test_updraft"), dt_s=0.01)
    params = params.replace(extra={"updraft_mps2": jnp.float32(9.81)})
    start = ball.BallState.make((0, 0, 5.0), (1.0, 0, 0))
    end = jax.jit(lambda p: ball.rollout(model, p, start, 10)[0].pos[-1])(params)
    np.testing.assert_allclose(end, [0.1, 0, 5.0], atol=1e-5)  # lift cancels gravity
    dz = jax.grad(lambda p: ball.fly(model, p, start, 0.1).pos[2])(params).extra["updraft_mps2"]
    assert float(dz) == pytest.approx(0.5 * 0.1 ** 2, rel=1e-4)
    path = tmp_path / "m.json"
    ball.save_model(path, model, params)
    model2, params2 = ball.load_model(path)
    assert model2 == model and float(params2.extra["updraft_mps2"]) == pytest.approx(9.81)
    with pytest.raises(InputError, match="extra.updraft_mps2"):
        ball.validate(params.replace(extra={"updraft_mps2": jnp.float32(np.nan)}))


def test_cli_writes_csv_and_json_events(tmp_path, capsys):
    out = tmp_path / "traj.csv"
    rc = main(["ball", "--p0", "0", "1.2", "0.3", "--v0", "0", "-5", "1", "--duration", "0.6",
               "--dt", "0.0005", "--out", str(out), "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    rows = list(csv.reader(out.open()))
    assert rows[0] == ["t", "x", "y", "z", "vx", "vy", "vz"]
    assert len(rows) - 1 == report["rows"] == 1201
    assert [float(v) for v in rows[1]] == [0, 0, 1.2, 0.3, 0, -5, 1]
    bounce = report["table_bounces"][0]
    assert bounce["side"] == "robot" and bounce["pos_m"][2] == pytest.approx(0.02, abs=1e-6)
    assert 0.3 < bounce["t_s"] < 0.45
    assert report["landing_side"] == "robot" and report["end"]["reason"] == "duration"
    assert report["net_crossings"][0]["height_above_net_m"] > 0


def test_cli_bad_flags_exit_2_and_write_nothing(tmp_path, capsys):
    out = tmp_path / "never.csv"
    base = ["ball", "--p0", "0", "1.2", "0.3", "--v0", "0", "-5", "1", "--out", str(out)]
    assert main(base + ["--duration", "-1"]) == 2
    assert main(base + ["--duration", "1", "--dt", "0"]) == 2
    assert main(base + ["--duration", "1", "--model", str(tmp_path / "nope.json")]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["ball", "--p0", "0", "1", "--v0", "0", "0", "0", "--duration", "1", "--out", str(out)])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert all(line.startswith("ttjax ball: error:") for line in err) and len(err) == 4
    assert not out.exists()


def test_fitted_models_load_without_the_sysid_library():
    """Every committed `ttjax sysid` ball_model.json loads in a process that imports ttjax.ball
    alone (as envs and `ttjax ball --model` do): its flight terms are ttjax.ball's own."""
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    files = sorted(str(p) for p in (root / "experiments" / "sysid").glob("*/ball_model.json"))
    assert files, "no fitted ball_model.json under experiments/sysid"
    code = ("import sys; from ttjax import ball\n"
            "for f in sys.argv[1:]:\n"
            "    m, p = ball.load_model(f); ball.validate(p); print(f, m.flight_terms)\n"
            "assert 'ttjax.sysid' not in sys.modules\n")
    out = subprocess.run([sys.executable, "-c", code, *files], capture_output=True, text=True, cwd=root)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "spin_drag" in out.stdout  # the MPI model names the spin-dependent drag


def test_spin_drag_term_is_drag_with_a_spin_ratio_coefficient():
    """spin_drag adds K_S r |w| to the quadratic drag's Kd |v| (S = r |w| / |v|); K_S absent = 0."""
    model, params = ball.isr_model()
    state = ball.BallState.make((0, 0, 1.0), (3.0, 0, 0), (0, 150.0, 0))
    a0, _ = ball.FLIGHT_TERMS["spin_drag"](params, state)
    np.testing.assert_allclose(a0, 0.0)
    p = params.replace(extra={"drag_spin_kd_per_m": jnp.float32(0.1)})
    a, w = ball.FLIGHT_TERMS["spin_drag"](p, state)
    np.testing.assert_allclose(a, [-0.1 * float(params.radius_m) * 150.0 * 3.0, 0, 0], rtol=1e-5)
    np.testing.assert_allclose(w, 0.0)
