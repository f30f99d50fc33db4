"""`ttjax bench env`: policy steps per second of the rally env, everything on, on this device.

Latency lines, ball with impacts, safety layer, rewards, observation history and auto-reset are
all in the measured step; the rollout is one `lax.scan` over K steps of B envs, timed after compile.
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
    parser.add_argument("--repeats", type=int, default=2, help="timed rollouts; the best is reported")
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


def measure_env(batch: int, steps: int, mode: str = "servo", kinematics: str = "mjx",
                substeps: int | None = None, latency: bool = True, repeats: int = 2) -> dict:
    """Throughput of `steps` auto-reset policy steps of `batch` rally envs, compile excluded."""
    from envs.rally import RallyConfig, RallyEnv
    from ttjax.errors import InputError

    for name, value in (("batch", batch), ("steps", steps), ("repeats", repeats), ("substeps", substeps)):
        if value is not None and value < 1:
            raise InputError(f"must be >= 1, got {value}", field=f"--{name}")
    kw = {} if substeps is None else {"substeps": substeps}
    env = RallyEnv(RallyConfig(robot_mode=mode, kinematics=kinematics, latency=latency, **kw))
    state, out, reset_s, first_s, best = time_open_loop(
        env, batch, steps, repeats,
        lambda e: (e.reward.sum(), e.done.sum(), e.metrics["physics_fault"].sum(), e.metrics["hit"].sum(),
                   e.metrics["reset_backlog"][0]))
    compile_s = reset_s + first_s
    policy_sps = batch * steps / best
    return {"policy_steps_per_s": policy_sps, "physics_steps_per_s": policy_sps * env.n_substeps,
            "batch": batch, "steps": steps, "mode": mode, "kinematics": kinematics,
            "substeps": env.n_substeps, "latency": latency, "device": device_name(),
            "wall_s": best, "compile_and_first_run_s": compile_s,
            "episodes_ended": float(out[1].sum()), "physics_faults": float(out[2].sum()),
            "hits": float(out[3].sum()), "mean_reset_backlog": float(out[4].mean()),
            "pool_refills": int(state.refills)}


def run(args) -> int:
    res = measure_env(args.batch, args.steps, args.mode, args.kinematics, args.substeps,
                      not args.no_latency, args.repeats)
    if args.json:
        print(json.dumps(res))
    else:
        print(f"{res['policy_steps_per_s'] / 1e6:.3f}M policy steps/s, {res['physics_steps_per_s'] / 1e6:.3f}M "
              f"physics steps/s ({args.mode}, {args.kinematics}, batch {args.batch}, {res['device']})")
    return 0
