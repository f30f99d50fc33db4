"""Exporter: ONNX vs numpy reference vs JAX policy, the numpy safety layer, the manifest loader."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ttjax import export, policies
from ttjax.errors import InputError
from ttjax.export_runtime import ManifestError, load_manifest
from ttjax.export_runtime import safety as np_safety

OBS_SHAPE = (8, 11)
N_OBS = 10_000


def _recorded_observations(shared_data, n, q_min, q_max, rng):
    """Frames of real recorded ball positions (rig_a, every 8 ms ~ the 75 Hz policy's 13 ms
    interpolated) beside joint positions drawn inside the limits: what the policy sees."""
    from ttjax.human_models import read_trajectories

    trajs = [t for t in read_trajectories(shared_data / "rig_a.csv").values() if len(t) >= 20]
    obs = np.empty((n, *OBS_SHAPE), np.float32)
    for i in range(n):
        t = trajs[rng.integers(len(trajs))]
        t0 = rng.uniform(t[0, 0], t[-1, 0] - 8 / 75)
        times = t0 + np.arange(8) / 75.0
        ball = np.stack([np.interp(times, t[:, 0], t[:, k]) for k in (1, 2, 3)], -1)
        q = rng.uniform(q_min, q_max)
        obs[i, :, :3] = ball
        obs[i, :, 3:] = q + rng.normal(0, 0.01, (8, 8)) * np.cumsum(np.ones((8, 8)), 0)
    return obs


@pytest.fixture(scope="module")
def limits():
    from ttjax.robot.limits import default_limits

    return default_limits()


_EXPORTS = {}


@pytest.fixture(scope="module", params=["cnn", "mlp"])
def exported(request, tmp_path_factory, limits, shared_data):
    if request.param not in _EXPORTS:
        _EXPORTS[request.param] = _make_export(request.param, tmp_path_factory, limits, shared_data)
    return _EXPORTS[request.param]


@pytest.fixture(scope="module")
def exported_cnn(tmp_path_factory, limits, shared_data):
    if "cnn" not in _EXPORTS:
        _EXPORTS["cnn"] = _make_export("cnn", tmp_path_factory, limits, shared_data)
    return _EXPORTS["cnn"]


def _make_export(kind, tmp_path_factory, limits, shared_data):
    cfg = policies.PolicyConfig(kind=kind)
    pol = policies.make(cfg, OBS_SHAPE, 8)
    params = pol.init(jax.random.PRNGKey(3))
    rng = np.random.default_rng(0)
    q_min, q_max = np.asarray(limits.q_min), np.asarray(limits.q_max)
    recorded = _recorded_observations(shared_data, N_OBS // 2, q_min, q_max, rng)
    # Statistics of the recorded observations (as training would have gathered them).
    rows = recorded[:500].reshape(-1, OBS_SHAPE[1]).astype(np.float64)
    norm = policies.ObsNorm(jnp.asarray(len(rows), jnp.float32), jnp.asarray(rows.mean(0), jnp.float32),
                            jnp.asarray(((rows - rows.mean(0)) ** 2).sum(0), jnp.float32))
    std = np.asarray(jnp.sqrt(norm.var + 1e-8))
    scale = np.asarray(limits.qd_max)
    rand = (rng.normal(0, 1, (N_OBS // 2, *OBS_SHAPE)) * 2 * std + np.asarray(norm.mean)).astype(np.float32)
    obs = np.concatenate([recorded, rand])

    @jax.jit
    def jax_apply(o):
        return jax.vmap(lambda x: pol.apply(params, norm.normalize(x, cfg.obs_clip), jnp.asarray(scale)))(o)

    out = tmp_path_factory.mktemp(kind) / "export"
    manifest = export.write_export(
        out, kind=kind, params=params, norm_mean=norm.mean, norm_std=std, obs_clip=cfg.obs_clip,
        action_scale=scale, obs_shape=OBS_SHAPE, dilations=policies.CNN_DILATIONS,
        observation={"channels": [{"name": f"c{i}", "unit": "m"} for i in range(11)], "frame_rate_hz": 75.0},
        action={"joints": ["j"] * 8, "units": ["m/s"] * 2 + ["rad/s"] * 6, "meaning": "tanh * scale"},
        rates_hz={"policy": 75.0}, limits=export.limits_section(limits), safety=export.safety_section(limits, 1 / 75),
        latency_ms={}, source={"test": True}, golden_obs=obs[:16], golden_actions=np.asarray(jax_apply(obs[:16])))
    return kind, out, manifest, jax_apply, obs, pol, params


def test_onnx_numpy_and_jax_agree_on_10000_observations(exported):
    kind, out, manifest, jax_apply, obs, pol, params = exported
    agree = export.agreement(out, jax_apply, obs)
    assert agree["n"] == N_OBS
    assert agree["onnx_vs_jax"] < 1e-5, agree
    assert agree["numpy_vs_jax"] < 1e-5, agree
    assert agree["max_abs_action"] > 0.1  # the policy is not trivially zero
    if kind == "cnn":
        assert manifest["policy"]["n_params"] == 976 == policies.n_params(params)


def test_loader_refuses_tampering(exported_cnn, tmp_path):
    import shutil

    _, out, *_ = exported_cnn
    load_manifest(out)
    # A changed weight file.
    bad = tmp_path / "w"
    shutil.copytree(out, bad)
    data = bytearray((bad / "policy.onnx").read_bytes())
    data[-5] ^= 1
    (bad / "policy.onnx").write_bytes(bytes(data))
    with pytest.raises(ManifestError, match="policy.onnx.*SHA-256"):
        load_manifest(bad)
    with pytest.raises(InputError):
        export.load(bad)
    # An edited manifest (limits loosened) and a wrong schema.
    for edit, match in ((lambda m: m["limits"]["qd_max"].__setitem__(0, 99.0), "manifest_sha256"),
                        (lambda m: m.__setitem__("schema", "ttjax.export/0"), "schema"),
                        (lambda m: m["policy"].pop("onnx"), "policy.onnx")):
        d = tmp_path / f"m{match}"
        shutil.copytree(out, d)
        m = json.loads((d / "manifest.json").read_text())
        edit(m)
        (d / "manifest.json").write_text(json.dumps(m))
        with pytest.raises(ManifestError, match=match):
            load_manifest(d)


def test_numpy_safety_layer_property_and_agreement(exported_cnn, limits):
    from ttjax.export_runtime import load
    from ttjax.robot.safety import safety_layer_with_scale

    _, out, *_ = exported_cnn
    exp = load(out)
    lim = exp.limits
    dt = exp.dt_s
    rng = np.random.default_rng(1)
    n = 10000
    q = rng.uniform(lim.q_min, lim.q_max, (n, 8))
    # Half the cases sit right at a limit, where the braking rule bites.
    edge = rng.random((n, 8)) < 0.15
    q = np.where(edge, np.where(rng.random((n, 8)) < 0.5, lim.q_min, lim.q_max) - np.sign(rng.normal(size=(n, 8))) * 1e-4, q)
    q = np.clip(q, lim.q_min, lim.q_max)
    prev = rng.uniform(-1.2, 1.2, (n, 8)) * lim.qd_max
    prev = np.clip(prev, *np_safety.joint_bounds(lim, q, dt))   # a previous output of the layer
    cmd = rng.uniform(-3, 3, (n, 8)) * lim.qd_max
    safe, scale = np_safety.safety_layer_with_scale(lim, q, prev, cmd, dt)
    tol = 1e-9
    assert np.all(np.abs(safe) <= lim.qd_max + tol)
    q_next = q + safe * dt
    assert np.all(q_next >= lim.q_min - tol) and np.all(q_next <= lim.q_max + tol)
    # Acceleration bound holds except where the table veto cut the command (rule 5).
    acc_ok = np.abs(safe - prev) <= lim.qdd_max * dt + 1e-9
    assert np.all(acc_ok[scale == 1.0])
    # Braking: toward a limit, no faster than braking at qdd_max per step can stop within it.
    a = lim.qdd_max
    brake_up = np.sqrt((a * dt / 2) ** 2 + 2 * a * (lim.q_max - q)) - a * dt / 2
    brake_lo = np.sqrt((a * dt / 2) ** 2 + 2 * a * (q - lim.q_min)) - a * dt / 2
    assert np.all(safe <= brake_up + tol) and np.all(-safe <= brake_lo + tol)
    # Table: over the table, the blade's lowest point never ends below the clearance height
    # (nor lower than it already was).
    h_now, over_now = np_safety._lowest_z(lim, q)
    h_next, over_next = np_safety._lowest_z(lim, q_next)
    guarded = over_now | over_next
    assert np.all(h_next[guarded] >= np.minimum(h_now[guarded], lim.table_clearance_m) - 1e-6)
    # The JAX layer gives the same commands (float32 vs float64).
    jax_safe, jax_scale = jax.jit(jax.vmap(lambda a, b, c: safety_layer_with_scale(limits, a, b, c, dt)))(
        jnp.asarray(q, jnp.float32), jnp.asarray(prev, jnp.float32), jnp.asarray(cmd, jnp.float32))
    jax_safe, jax_scale = np.asarray(jax_safe), np.asarray(jax_scale)
    same = np.all(np.abs(jax_safe - safe) <= 1e-4 * np.maximum(1.0, lim.qd_max), axis=1)
    assert np.all(same), np.abs(jax_safe - safe).max()
    assert (scale < 1).sum() > 20  # the table rule was exercised


def test_reference_runs_without_jax_or_ttjax(exported_cnn):
    """The copied `reference/` package loads the export and reproduces the golden actions with
    numpy alone (what a robot runtime without this project would do)."""
    import subprocess
    import sys

    _, out, *_ = exported_cnn
    code = (
        "import sys, numpy as np\n"
        f"sys.path.insert(0, {str(out)!r})\n"
        "import reference\n"
        f"e = reference.load({str(out)!r})\n"
        f"g = np.load({str(out / 'golden_observations.npz')!r})\n"
        "err = np.abs(e.policy(g['observation']) - g['joint_velocity_command']).max()\n"
        "safe = e.safe_command(np.zeros(8), np.zeros(8), np.full(8, 100.0))\n"
        "assert err < 1e-5, err\n"
        "assert np.all(np.abs(safe) <= e.limits.qdd_max * e.dt_s + 1e-12)\n"
        "assert not any(m == 'jax' or m.startswith(('jax.', 'ttjax')) for m in sys.modules), 'imported jax/ttjax'\n"
        "print('ok')\n")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=out, timeout=60)
    assert res.returncode == 0 and res.stdout.strip() == "ok", res.stderr


def test_agreement_tolerance_scales_with_the_action():
    """float32 resolution at the action's scale: 3e-5 on 10 rad/s actions passes, on 1 rad/s ones it fails."""
    ok = {"onnx_vs_jax": 3e-5, "numpy_vs_jax": 2e-5, "max_abs_action": 10.5}
    assert export.agreement_ok(ok)
    assert not export.agreement_ok(dict(ok, max_abs_action=1.0))
    assert not export.agreement_ok(dict(ok, numpy_vs_jax=2e-4))
