"""`ttjax bench env`: policy steps per second of the rally env, everything on, on this device.

`--rollout training` (the default) times what BGS trains on: B episodes of the policy (the
shipped update-24700 CNN with its observation statistics, or `--policy DIR|random`), each a
perturbation theta + sigma eps as a `bgs_sim` update draws them, normalised observations, played
until every episode has ended or the preset's horizon (es.make_batch_rollout, compacted as
episodes end, the learner's default speed switches); the figure counts the env steps the live
episodes took. `--rollout open-loop` times B envs under a smooth command through `AutoReset` for
`--steps` steps, the env alone. Latency lines, ball with impacts, safety layer, rewards and the
observation history are in both; timed after compile, best of `--repeats`.
"""

from __future__ import annotations

import argparse
import json
import os
import time

HELP = "measure env throughput: policy and physics steps per second (JSON with the device)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("target", choices=["env"], help="what to measure")
    parser.add_argument("--batch", type=int, default=1024, help="parallel envs")
    parser.add_argument("--steps", type=int, default=100, help="policy steps per timed rollout")
    parser.add_argument("--mode", choices=["servo", "dynamics"], default="servo", help="robot model")
    parser.add_argument("--kinematics", choices=["mjx", "chain"], default="mjx",
                        help="paddle pose by mjx.kinematics or the plain-array chain")
    parser.add_argument("--substeps", type=int, default=None, help="physics steps per policy step (default: the env's)")
    parser.add_argument("--no-latency", action="store_true", help="turn the Table 4 delays off")
    parser.add_argument("--servo-model", default="", metavar="PATH",
                        help="servo mode's servo_model.json (ttjax sysid-robot's; format 2: the coupled model) "
                             "(default: ttjax/data/servo_params.json)")
    parser.add_argument("--repeats", type=int, default=2, help="timed rollouts; the best is reported")
    parser.add_argument("--rollout", choices=["training", "open-loop"], default="training",
                        help="training: BGS's episodes of a policy; open-loop: a smooth command through AutoReset")
    parser.add_argument("--policy", default="shipped",
                        help="training rollout's policy: 'shipped' (experiments/results/h200_bgs_warm_24700), "
                             "'random' (the CNN's init) or a rally run folder")
    parser.add_argument("--json", action="store_true", help="print one JSON object only")


def device_name() -> str:
    import jax

    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"CPU, {os.cpu_count()} cores"
    return f"{d.platform.upper()} {getattr(d, 'device_kind', '')}".strip()


def time_open_loop(env, batch: int, steps: int, repeats: int, record):
    """Time `steps` auto-reset policy steps of `batch` envs of `env` under a smooth, joint-varying open-loop
    command (not a policy: the env alone is measured), one jitted `lax.scan`. `record(env_state)` gives the
    per-step values to keep. Returns (state, the recorded values (steps, ...), reset compile s, compile and
    first run s, best of `repeats` runs s)."""
    import jax
    import jax.numpy as jnp

    from envs.wrappers import AutoReset

    envs = AutoReset(env)
    scale = env.action_scale
    freqs = jnp.linspace(0.5, 2.0, env.action_size)

    @jax.jit
    def rollout(state):
        def body(s, t):
            phase = t.astype(jnp.float32) * env.dt * freqs * 2 * jnp.pi
            action = jnp.broadcast_to(0.3 * scale * jnp.sin(phase), (batch, env.action_size))
            s = envs.step(s, action)
            return s, record(s.env)

        return jax.lax.scan(body, state, jnp.arange(steps))

    reset = jax.jit(lambda k: envs.reset(k, batch))
    t0 = time.perf_counter()
    state = jax.block_until_ready(reset(jax.random.key(0)))
    reset_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    state, out = jax.block_until_ready(rollout(state))
    first_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        state, out = jax.block_until_ready(rollout(state))
        best = min(best, time.perf_counter() - t0)
    return state, out, reset_s, first_s, best


def _check_servo_model(servo_model: str) -> None:
    """A bad --servo-model is one line before any work (the env would compile its ball and chain first)."""
    if servo_model:
        from ttjax.robot.servo import load_servo_params

        load_servo_params(servo_model)


def measure_env(batch: int, steps: int, mode: str = "servo", kinematics: str = "mjx",
                substeps: int | None = None, latency: bool = True, repeats: int = 2, servo_model: str = "") -> dict:
    """Throughput of `steps` auto-reset policy steps of `batch` rally envs, compile excluded."""
    from envs.rally import RallyConfig, RallyEnv
    from ttjax.errors import InputError

    for name, value in (("batch", batch), ("steps", steps), ("repeats", repeats), ("substeps", substeps)):
        if value is not None and value < 1:
            raise InputError(f"must be >= 1, got {value}", field=f"--{name}")
    _check_servo_model(servo_model)
    kw = {} if substeps is None else {"substeps": substeps}
    env = RallyEnv(RallyConfig(robot_mode=mode, kinematics=kinematics, latency=latency, servo_model=servo_model, **kw))
    state, out, reset_s, first_s, best = time_open_loop(
        env, batch, steps, repeats,
        lambda e: (e.reward.sum(), e.done.sum(), e.metrics["physics_fault"].sum(), e.metrics["hit"].sum(),
                   e.metrics["reset_backlog"][0]))
    compile_s = reset_s + first_s
    policy_sps = batch * steps / best
    return {"policy_steps_per_s": policy_sps, "physics_steps_per_s": policy_sps * env.n_substeps,
            "batch": batch, "steps": steps, "mode": mode, "kinematics": kinematics,
            "substeps": env.n_substeps, "latency": latency, "servo_model": servo_model, "device": device_name(),
            "wall_s": best, "compile_and_first_run_s": compile_s,
            "episodes_ended": float(out[1].sum()), "physics_faults": float(out[2].sum()),
            "hits": float(out[3].sum()), "mean_reset_backlog": float(out[4].mean()),
            "pool_refills": int(state.refills)}


SHIPPED = "experiments/results/h200_bgs_warm_24700"


def _policy_dir(spec: str):
    """--policy's run folder (None: 'random'), checked before any work."""
    from pathlib import Path

    from ttjax.trainers import rally

    if spec == "random":
        return None
    path = Path(__file__).resolve().parents[2] / SHIPPED if spec == "shipped" else Path(spec)
    return rally.check_run_folder(str(path), field="--policy")


def _policy(spec: str, path, obs_shape, n_act):
    """(FlatPolicy, theta (d,), ObsNorm, its normalised-observation clip, what it is) of --policy
    (`path`: its checked run folder, None for 'random')."""
    import jax

    from ttjax import policies
    from ttjax.trainers.rally import load_flat_policy

    if path is None:
        pcfg = policies.PolicyConfig()
        flat = policies.flat(policies.make(pcfg, obs_shape, n_act), jax.random.PRNGKey(0))
        return flat, flat.theta0, policies.ObsNorm.create(obs_shape[-1]), pcfg.obs_clip, f"random init ({pcfg.kind})"
    flat, theta, norm, cfg, _ = load_flat_policy(path)
    what = "update-24700, shipped" if spec == "shipped" else str(path)
    return flat, theta, norm, cfg.policy.obs_clip, f"{what} ({cfg.policy.kind})"


def measure_training_rollout(batch: int, mode: str = "servo", kinematics: str = "mjx", substeps: int | None = None,
                             latency: bool = True, repeats: int = 2, policy: str = "shipped",
                             servo_model: str = "") -> dict:
    """Env steps per second of `batch` BGS training episodes (module docstring), compile excluded."""
    import jax
    import jax.numpy as jnp

    from envs.rally import RallyConfig, RallyEnv
    from ttjax.errors import InputError
    from ttjax.learners import es
    from ttjax.trainers import rally

    for name, value in (("batch", batch), ("repeats", repeats), ("substeps", substeps)):
        if value is not None and value < 1:
            raise InputError(f"must be >= 1, got {value}", field=f"--{name}")
    path = _policy_dir(policy)                           # a bad --policy before any work
    _check_servo_model(servo_model)
    kw = {} if substeps is None else {"substeps": substeps}
    env = RallyEnv(RallyConfig(robot_mode=mode, kinematics=kinematics, latency=latency, servo_model=servo_model, **kw))
    obs_shape, n_act = env.spaces()
    flat, theta, norm, obs_clip, what = _policy(policy, path, obs_shape, n_act)
    lcfg = es.ESConfig(preset="bgs_sim").resolved()
    sp = lcfg.speed
    rollouts = es.make_batch_rollout(env, flat, lcfg.horizon, rally.action_scale(env), obs_clip, lcfg.obs_norm,
                                     min_batch=sp.compact_min_batch, fraction=sp.compact_fraction,
                                     stages=sp.compact_stages, more_above=sp.compact_more_above)
    k_eps, k_env = jax.random.split(jax.random.PRNGKey(0))
    thetas = theta + lcfg.sigma * jax.random.normal(k_eps, (batch, theta.shape[0]), jnp.float32)
    keys = jax.random.split(k_env, batch)
    run = jax.jit(lambda th, k: rollouts(th, norm, k))
    t0 = time.perf_counter()
    out = jax.block_until_ready(run(thetas, keys))
    first_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(run(thetas, keys))
        best = min(best, time.perf_counter() - t0)
    steps = jax.device_get(out.steps)
    live = float(steps.sum())
    return {"rollout": "training", "policy": what, "policy_steps_per_s": live / best,
            "physics_steps_per_s": live * env.n_substeps / best, "episodes": batch, "horizon": lcfg.horizon,
            "mean_episode_steps": float(steps.mean()), "longest_episode_steps": int(steps.max()),
            "faulted_episodes": int(jax.device_get(out.faulted).sum()), "sigma": lcfg.sigma,
            "batch": batch, "mode": mode, "kinematics": kinematics, "substeps": env.n_substeps, "latency": latency,
            "servo_model": servo_model, "device": device_name(), "wall_s": best, "compile_and_first_run_s": first_s}


def run(args) -> int:
    if args.rollout == "training":
        res = measure_training_rollout(args.batch, args.mode, args.kinematics, args.substeps, not args.no_latency,
                                       args.repeats, args.policy, args.servo_model)
    else:
        res = measure_env(args.batch, args.steps, args.mode, args.kinematics, args.substeps,
                          not args.no_latency, args.repeats, args.servo_model)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['policy_steps_per_s'] / 1e6:.3f}M policy steps/s, {res['physics_steps_per_s'] / 1e6:.3f}M "
              f"physics steps/s ({args.rollout}, {args.mode}, {args.kinematics}, batch {args.batch}, {res['device']})")
    return 0
