"""Export a trained policy for the robot runtime: ONNX graph, numpy reference, manifest.

The ONNX graph holds the observation normalization and the policy (Conv with dilations, Tanh,
Sigmoid, Mul for the CNN; MatMul for the MLP), built with `onnx.helper` from the trained
parameters; `ttjax.export_runtime` is the numpy reference and the loader that checks hashes.
"""

from __future__ import annotations

import datetime
import os
import shutil
import tempfile
from pathlib import Path
from typing import Mapping

import numpy as np

from ttjax.errors import InputError
from ttjax.export_runtime import manifest as mf
from ttjax.export_runtime.policy import ReferencePolicy

ONNX_OPSET = 17
ONNX_NAME = "policy.onnx"
PARAMS_NAME = "policy_reference.npz"
GOLDEN_NAME = "golden_observations.npz"
REFERENCE_DIR = "reference"
INPUT_NAME = "observation"
OUTPUT_NAME = "joint_velocity_command"


# ------------------------------------------------------------------ parameters as flat arrays
def flatten_params(params, prefix: str = "") -> dict[str, np.ndarray]:
    """A `ttjax.policies` parameter pytree -> {'conv1/tanh/w': array, ...} (float32)."""
    out = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten_params(value, name + "/"))
        else:
            out[name] = np.asarray(value, np.float32)
    return out


def reference_arrays(params, norm_mean, norm_std, obs_clip, action_scale) -> dict[str, np.ndarray]:
    """Everything the numpy reference needs, in one flat dict (what `policy_reference.npz` holds)."""
    arrays = flatten_params(params)
    arrays["norm/mean"] = np.asarray(norm_mean, np.float32)
    arrays["norm/std"] = np.asarray(norm_std, np.float32)
    arrays["norm/clip"] = np.asarray(obs_clip, np.float32)
    arrays["action/scale"] = np.asarray(action_scale, np.float32)
    return arrays


# ------------------------------------------------------------------ the ONNX graph
def build_onnx(kind: str, arrays: Mapping[str, np.ndarray], obs_shape, dilations=(1, 2, 4)):
    """ONNX model: observation (N, frames, channels) -> joint velocity commands (N, joints)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    frames, channels = (int(s) for s in obs_shape)
    inits, nodes = [], []

    def const(name, value):
        inits.append(numpy_helper.from_array(np.asarray(value, np.float32), name))
        return name

    def node(op, inputs, name, **attrs):
        nodes.append(helper.make_node(op, inputs, [name], name=name, **attrs))
        return name

    x = node("Sub", [INPUT_NAME, const("norm_mean", arrays["norm/mean"])], "centred")
    x = node("Div", [x, const("norm_std", arrays["norm/std"])], "scaled")
    clip = float(arrays["norm/clip"])
    x = node("Clip", [x, const("clip_lo", np.float32(-clip)), const("clip_hi", np.float32(clip))], "normalized")
    if kind == "cnn":
        x = node("Transpose", [x], "channels_first", perm=[0, 2, 1])  # (N, C, T) for Conv
        for i, dil in enumerate(dilations, start=1):
            def conv(part):
                # ttjax.policies stores w as (kernel, c_in, c_out); ONNX Conv wants (c_out, c_in, kernel).
                w = np.transpose(arrays[f"conv{i}/{part}/w"], (2, 1, 0))
                return node("Conv", [x, const(f"conv{i}_{part}_w", w), const(f"conv{i}_{part}_b",
                            arrays[f"conv{i}/{part}/b"])], f"conv{i}_{part}", kernel_shape=[w.shape[2]],
                            dilations=[int(dil)], strides=[1], pads=[0, 0])
            h = node("Tanh", [conv("tanh")], f"conv{i}_tanh_act")
            if f"conv{i}/gate/w" in arrays:
                g = node("Sigmoid", [conv("gate")], f"conv{i}_gate_act")
                h = node("Mul", [h, g], f"conv{i}_gated")
            x = h
        inits.append(numpy_helper.from_array(np.asarray(-1, np.int64), "last_step"))
        x = node("Gather", [x, "last_step"], "last_step_features", axis=2)  # (N, C_out)
    elif kind == "mlp":
        inits.append(numpy_helper.from_array(np.asarray([0, frames * channels], np.int64), "flat_shape"))
        x = node("Reshape", [x, "flat_shape"], "flat")
        i = 1
        while f"dense{i}/w" in arrays:
            x = node("MatMul", [x, const(f"dense{i}_w", arrays[f"dense{i}/w"])], f"dense{i}_matmul")
            x = node("Add", [x, const(f"dense{i}_b", arrays[f"dense{i}/b"])], f"dense{i}_add")
            x = node("Tanh", [x], f"dense{i}_act")
            i += 1
    else:
        raise InputError(f"cannot export policy kind {kind!r} (cnn or mlp)", field="policy.kind")
    n_act = int(np.asarray(arrays["action/scale"]).shape[0])
    nodes.append(helper.make_node("Mul", [x, const("action_scale", arrays["action/scale"])], [OUTPUT_NAME],
                                  name="action_scale_mul"))
    graph = helper.make_graph(
        nodes, "ttjax_policy",
        [helper.make_tensor_value_info(INPUT_NAME, TensorProto.FLOAT, ["batch", frames, channels])],
        [helper.make_tensor_value_info(OUTPUT_NAME, TensorProto.FLOAT, ["batch", n_act])],
        initializer=inits)
    model = helper.make_model(graph, producer_name="ttjax", opset_imports=[helper.make_opsetid("", ONNX_OPSET)])
    model.ir_version = min(model.ir_version, 9)  # readable by onnxruntime releases of the last years
    onnx.checker.check_model(model, full_check=True)
    return model


def onnx_session(path, threads: int = 1):
    """An onnxruntime session on one CPU core (the runtime's budget is measured that way)."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(str(path), sess_options=opts, providers=["CPUExecutionProvider"])


# ------------------------------------------------------------------ the export folder
def _versions() -> dict:
    import jax
    import onnx

    import ttjax

    v = {"ttjax": ttjax.__version__, "jax": jax.__version__, "numpy": np.__version__,
         "onnx": onnx.__version__, "onnx_opset": ONNX_OPSET}
    try:
        import onnxruntime

        v["onnxruntime"] = onnxruntime.__version__
    except ImportError:  # the runtime may bring its own
        pass
    return v


def write_export(out_dir, *, kind: str, params, norm_mean, norm_std, obs_clip: float, action_scale,
                 obs_shape, dilations, observation: Mapping, action: Mapping, rates_hz: Mapping,
                 limits: Mapping, safety: Mapping, latency_ms: Mapping, source: Mapping,
                 golden_obs=None, golden_actions=None, n_params: int | None = None) -> dict:
    """Write the export folder atomically (built beside `out_dir`, then renamed); returns the manifest.

    `observation` carries at least `channels` (list of {name, unit}) and `frame_rate_hz`;
    `limits` q_min/q_max/qd_max/qdd_max (joint order `action['joints']`) and `units`;
    `safety` at least `dt_s` plus whatever `export_runtime.safety` reads.
    """
    out_dir = Path(out_dir)
    arrays = reference_arrays(params, norm_mean, norm_std, obs_clip, action_scale)
    model = build_onnx(kind, arrays, obs_shape, dilations)
    out_dir.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(dir=out_dir.parent, prefix=f".{out_dir.name}.tmp"))
    try:
        (tmp / ONNX_NAME).write_bytes(model.SerializeToString())
        np.savez(tmp / PARAMS_NAME, **arrays)
        files = [ONNX_NAME, PARAMS_NAME]
        if golden_obs is not None:
            np.savez(tmp / GOLDEN_NAME, observation=np.asarray(golden_obs, np.float32),
                     joint_velocity_command=np.asarray(golden_actions, np.float32))
            files.append(GOLDEN_NAME)
        # The numpy reference travels with the export so a runtime without ttjax can run it.
        ref_src = Path(mf.__file__).parent
        (tmp / REFERENCE_DIR).mkdir()
        for py in sorted(ref_src.glob("*.py")):
            shutil.copyfile(py, tmp / REFERENCE_DIR / py.name)
            files.append(f"{REFERENCE_DIR}/{py.name}")
        manifest = {
            "schema": mf.SCHEMA,
            "manifest_sha256": "",
            "created_utc": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
            "versions": _versions(),
            "source": dict(source),
            "policy": {"kind": kind, "onnx": ONNX_NAME, "reference_params": PARAMS_NAME,
                       "input_name": INPUT_NAME, "output_name": OUTPUT_NAME,
                       "n_params": int(n_params if n_params is not None else
                                       sum(v.size for k, v in arrays.items() if not k.startswith(("norm/", "action/")))),
                       "dilations": [int(d) for d in dilations],
                       "input_shape": ["batch", int(obs_shape[0]), int(obs_shape[1])],
                       "golden": GOLDEN_NAME if golden_obs is not None else None},
            "observation": {"frames": int(obs_shape[0]), **dict(observation),
                            "normalization": {"mean": arrays["norm/mean"].tolist(),
                                              "std": arrays["norm/std"].tolist(),
                                              "clip": float(obs_clip),
                                              "formula": "clip((obs - mean) / std, -clip, clip)"}},
            "action": dict(action) | {"scale": np.asarray(action_scale, np.float64).tolist()},
            "rates_hz": dict(rates_hz),
            "limits": dict(limits),
            "safety": dict(safety),
            "latency_ms": dict(latency_ms),
            "files": {name: mf.sha256_file(tmp / name) for name in files},
        }
        manifest["manifest_sha256"] = mf.canonical_sha256(manifest)
        from ttjax.runs import write_json

        write_json(tmp / mf.MANIFEST_NAME, manifest)
        mf.load_manifest(tmp)  # refuse to publish an export its own loader would refuse
        from ttjax.runs import replace_dir

        replace_dir(tmp, out_dir)   # 0755 like a plain mkdir (mkdtemp makes 0700); an old export goes whole
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return manifest


def limits_section(limits) -> dict:
    """The manifest's `limits`: `ttjax.robot.RobotLimits` joint limits as lists, with units."""
    from ttjax.robot.limits import JOINT_NAMES

    units = {"q": [], "qd": [], "qdd": []}
    for name in JOINT_NAMES:
        lin = name.startswith("gantry")
        units["q"].append("m" if lin else "rad")
        units["qd"].append("m/s" if lin else "rad/s")
        units["qdd"].append("m/s^2" if lin else "rad/s^2")
    return {"joints": list(JOINT_NAMES), "units": units,
            **{k: np.asarray(getattr(limits, k), np.float64).tolist() for k in ("q_min", "q_max", "qd_max", "qdd_max")}}


def safety_section(limits, dt_s: float) -> dict:
    """The manifest's `safety`: step, table-veto geometry and the kinematic chain the port needs."""
    from ttjax.robot import safety as robot_safety

    c = limits.chain
    arr = lambda x: np.asarray(x, np.float64).tolist()  # noqa: E731
    return {"dt_s": float(dt_s), "table_scale_iters": int(robot_safety.TABLE_SCALE_ITERS),
            "table_scale_aim_m": float(robot_safety.TABLE_SCALE_AIM_M),
            "table_brake_mps2": float(limits.table_brake_mps2),
            "paddle_radius_m": float(limits.paddle_radius_m),
            "paddle_half_thickness_m": float(limits.paddle_half_thickness_m),
            "table_clearance_m": float(limits.table_clearance_m),
            "table_half_extent_m": arr(limits.table_half_extent_m),
            "chain": {"joint_pos": arr(c.joint_pos), "joint_rot": arr(c.joint_rot), "joint_axis": arr(c.joint_axis),
                      "joint_is_slide": np.asarray(c.joint_is_slide, bool).tolist(),
                      "paddle_pos": arr(c.paddle_pos), "paddle_rot": arr(c.paddle_rot)},
            "reference": f"{REFERENCE_DIR}/safety.py",
            "rules": "clip to qd_max; |qd - qd_prev| <= qdd_max dt; position + braking bounds; "
                     "one scale in [0, 1] (regula falsi, table_scale_iters steps) so the blade's lowest "
                     "point descends at most a table_brake_mps2 braking step toward table_clearance_m"}


# Seed 000 E: the observation is timesteps x [ball position, robot joint position] (8 x 11);
# used when the env does not describe its own channels.
def _default_channels():
    from ttjax.robot.limits import JOINT_NAMES

    ball = [{"name": f"ball_{a}", "unit": "m", "frame": "world (table centre, z up, +y to the opponent)"}
            for a in "xyz"]
    joints = [{"name": f"q_{n}", "unit": "m" if n.startswith("gantry") else "rad"} for n in JOINT_NAMES]
    return ball + joints


def export_checkpoint(run_dir, out_dir, n_golden: int = 64) -> dict:
    """Export the policy of a rally run folder (`ttjax train` output) to `out_dir`; the manifest."""
    return _export_run(run_dir, out_dir, n_golden)[0]


def _export_run(run_dir, out_dir, n_golden: int = 64):
    """(manifest, jax_apply over batched raw observations, observation mean, std)."""
    import jax
    import jax.numpy as jnp

    from ttjax import latency, policies
    from ttjax.robot.limits import JOINT_NAMES, default_limits
    from ttjax.trainers import rally

    run_dir = Path(run_dir)
    if not (run_dir / "config.json").is_file():
        raise InputError("not a rally run folder (no config.json)", file=str(run_dir))
    params, cfg_dict, norm = rally.load_policy(run_dir)
    from ttjax import config as cfgmod

    cfg = cfgmod.from_dict(rally.RallyConfig, cfg_dict, file=str(run_dir / "config.json"))
    env = rally.make_env(cfg, cfg.player)
    obs_shape = tuple(int(s) for s in env.observation_size)
    scale = np.asarray(rally.action_scale(env), np.float64)
    pol = policies.make(cfg.policy, obs_shape, int(env.action_size))
    limits = getattr(env, "limits", None) or default_limits()
    std = np.asarray(jnp.sqrt(norm.var + 1e-8), np.float32)
    use_norm = bool(cfg_dict["learner"].get("obs_norm", True))
    if not use_norm:  # the policy saw raw observations: identity normalization, no clip
        mean, std, clip = np.zeros(obs_shape[1], np.float32), np.ones(obs_shape[1], np.float32), 3.0e38
    else:
        mean, clip = np.asarray(norm.mean, np.float32), float(cfg.policy.obs_clip)

    def jax_apply(obs):
        x = (obs - mean) / std
        x = jnp.clip(x, -clip, clip)
        return jax.vmap(lambda o: pol.apply(params, o, jnp.asarray(scale, jnp.float32)))(x)

    rng = np.random.default_rng(0)
    golden = (rng.normal(size=(n_golden, *obs_shape)) * std + mean).astype(np.float32)
    lat = getattr(env, "latency_params", None) or latency.load_table()
    latency_ms = {c: {"mean": float(np.asarray(lat.mean_s)[i] * 1e3), "std": float(np.asarray(lat.std_s)[i] * 1e3)}
                  for i, c in enumerate(latency.COMPONENTS)}
    latency_ms["source"] = "drawn per episode in training (seed 000 Table 4, ttjax/data/latency.yaml)"
    channels = list(getattr(env, "observation_channels", None) or _default_channels())
    dt = float(env.dt)
    units = ["m/s" if n.startswith("gantry") else "rad/s" for n in JOINT_NAMES]
    manifest = write_export(
        out_dir, kind=cfg.policy.kind, params=params, norm_mean=mean, norm_std=std, obs_clip=clip,
        action_scale=scale, obs_shape=obs_shape, dilations=getattr(policies, "CNN_DILATIONS", (1, 2, 4)),
        observation={"channels": channels, "frame_rate_hz": 1.0 / dt, "order": "oldest frame first",
                     "layout": "(frames, channels), float32"},
        action={"joints": list(JOINT_NAMES), "units": units,
                "meaning": "joint velocity commands = tanh(network) * scale; pass through the safety layer"},
        rates_hz={"policy": 1.0 / dt, "physics": 1.0 / float(env.sim_dt)},
        limits=limits_section(limits), safety=safety_section(limits, dt), latency_ms=latency_ms,
        source={"run_dir": str(run_dir.resolve()), "player": cfg.player, "seed": cfg.seed,
                "updates": int(cfg.updates), "learner": cfg_dict["learner"], "config": cfg_dict},
        golden_obs=golden, golden_actions=np.asarray(jax_apply(jnp.asarray(golden))),
        n_params=policies.n_params(params))
    return manifest, jax.jit(jax_apply), mean, std


# The exported policy must reproduce the JAX one to float32 resolution at the action's own scale: each
# float32 path (onnxruntime, numpy, XLA) rounds differently, 2-4e-5 rad/s apart on actions up to 10.5 rad/s
# (the update-24700 policy), i.e. a few parts in 1e6 of the largest action.
AGREEMENT_REL_TOL = 1e-5


def agreement_ok(agree: dict) -> bool:
    """True when onnxruntime and the numpy reference are within AGREEMENT_REL_TOL x max(1, largest |action|)
    of JAX (an `agreement` report)."""
    tol = AGREEMENT_REL_TOL * max(1.0, agree["max_abs_action"])
    return max(agree["onnx_vs_jax"], agree["numpy_vs_jax"]) <= tol


def agreement(export_dir, jax_apply, observations) -> dict:
    """Largest |difference| between onnxruntime, the numpy reference and `jax_apply` (batched obs)."""
    exp = load(export_dir)
    obs = np.asarray(observations, np.float32)
    sess = onnx_session(exp.onnx_path)
    a_onnx = sess.run([OUTPUT_NAME], {INPUT_NAME: obs})[0]
    a_ref = exp.policy(obs)
    a_jax = np.asarray(jax_apply(obs))
    return {"n": int(obs.shape[0]),
            "onnx_vs_jax": float(np.max(np.abs(a_onnx - a_jax))),
            "numpy_vs_jax": float(np.max(np.abs(a_ref - a_jax))),
            "onnx_vs_numpy": float(np.max(np.abs(a_onnx - a_ref))),
            "max_abs_action": float(np.max(np.abs(a_jax)))}


def load(export_dir):
    """`export_runtime.load` with its refusal turned into an `InputError` for the CLI."""
    from ttjax.export_runtime import load as runtime_load

    try:
        return runtime_load(export_dir)
    except mf.ManifestError as err:
        raise InputError(str(err)) from None


def time_one_step(export_dir, obs, repeats: int = 2000) -> dict:
    """Median and 99th-percentile wall time (ms) of one single-observation step on one core."""
    import time

    exp = load(export_dir)
    sess = onnx_session(exp.onnx_path, threads=1)
    x = np.asarray(obs, np.float32)[None]
    out = {}
    for name, fn in (("onnxruntime", lambda: sess.run([OUTPUT_NAME], {INPUT_NAME: x})),
                     ("numpy_reference", lambda: exp.policy(x))):
        for _ in range(100):
            fn()
        ts = np.empty(repeats)
        for i in range(repeats):
            t0 = time.perf_counter()
            fn()
            ts[i] = time.perf_counter() - t0
        out[name] = {"median_ms": float(np.median(ts) * 1e3), "p99_ms": float(np.percentile(ts, 99) * 1e3)}
    return out


__all__ = ["build_onnx", "write_export", "agreement", "agreement_ok", "AGREEMENT_REL_TOL", "load", "time_one_step", "ReferencePolicy"]
