"""Robot-model throughput: policy steps/s of the `servo` mode (mjx.kinematics + servo_step)
and the `dynamics` mode (mjx.step x n substeps), vmapped + jitted, over batch sizes.

  python experiments/bench/robot_gpu.py --json                       # GPU: 1k..64k envs
  python experiments/bench/robot_gpu.py --json --batch 64 256 --steps 20   # CPU smoke run
Prints one JSON object (device, versions, one row per mode and batch). REFERENCE.md anchors
(one H100): servo 71M policy steps/s at 16k envs; dynamics 2.2M at 16k, 2.65M at 64k.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time

import jax
import jax.numpy as jnp


def build(mode: str, n_substeps: int, n_steps: int):
    """A jitted function running n_steps policy steps of `mode` for a batch; returns a
    scalar that depends on every env's state (so nothing is dead-code eliminated)."""
    from ttjax import robot
    from ttjax.robot.limits import read_limits_file

    lim = robot.default_limits()
    mx = robot.load_mjx()
    params = robot.load_servo_params()
    dt_s = 1.0 / read_limits_file()["policy_rate_hz"]
    q0 = robot.home_q()

    def commands(key, batch):
        return jax.random.uniform(key, (n_steps, batch, 8), minval=-0.3, maxval=0.3) * lim.qd_max

    if mode in ("servo", "servo_chain", "servo_substeps"):
        def env_step(state, cmd):
            q, qd = state
            if mode == "servo_substeps":  # the paddle pose at every physics substep (for the ball)
                def sub(s, _):
                    s = robot.servo_step(params, lim, s[0], s[1], cmd, dt_s / n_substeps)
                    return s, robot.paddle_pose(mx, s[0])[0]
                (q, qd), pads = jax.lax.scan(sub, (q, qd), None, length=n_substeps)
                return (q, qd), pads[-1]
            q, qd = robot.servo_step(params, lim, q, qd, cmd, dt_s)
            pose = robot.chain_paddle_pose(lim.chain, q) if mode == "servo_chain" else robot.paddle_pose(mx, q)
            return (q, qd), pose[0]

        def run(key, batch):
            state = (jnp.tile(q0, (batch, 1)), jnp.zeros((batch, 8)))
            def body(s, cmd):
                s, pad = jax.vmap(env_step)(s, cmd)
                return s, pad[:, 2].sum()
            s, pads = jax.lax.scan(body, state, commands(key, batch))
            return pads.sum() + s[0].sum()
    elif mode == "dynamics":
        def run(key, batch):
            data = jax.vmap(lambda _: robot.make_dynamics_data(mx, q0))(jnp.arange(batch))
            def body(d, cmd):
                d = jax.vmap(lambda dd, c: robot.dynamics_step(mx, dd, c, n_substeps))(d, cmd)
                return d, d.site_xpos[:, 0, 2].sum()
            d, pads = jax.lax.scan(body, data, commands(key, batch))
            return pads.sum() + d.qpos.sum()
    else:
        raise ValueError(mode)
    return jax.jit(run, static_argnums=1)


def measure(mode: str, batch: int, n_substeps: int, n_steps: int, repeats: int) -> dict:
    fn = build(mode, n_substeps, n_steps)
    key = jax.random.PRNGKey(0)
    t0 = time.perf_counter()
    fn(key, batch).block_until_ready()
    compile_s = time.perf_counter() - t0
    times = []
    for i in range(repeats):
        t0 = time.perf_counter()
        fn(jax.random.PRNGKey(i + 1), batch).block_until_ready()
        times.append(time.perf_counter() - t0)
    best = min(times)
    return {"mode": mode, "batch": batch, "policy_steps": n_steps, "substeps": n_substeps,
            "policy_steps_per_s": batch * n_steps / best,
            "physics_steps_per_s": batch * n_steps * (n_substeps if mode in ("dynamics", "servo_substeps") else 1) / best,
            "best_s": best, "median_s": sorted(times)[len(times) // 2], "compile_s": compile_s}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--batch", type=int, nargs="+", default=[1024, 4096, 16384, 65536])
    parser.add_argument("--modes", nargs="+", default=["servo", "servo_chain", "servo_substeps", "dynamics"])
    parser.add_argument("--steps", type=int, default=100, help="policy steps per timed call")
    parser.add_argument("--substeps", type=int, default=None, help="default: robot_limits.yaml")
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--json", action="store_true", help="one JSON object on stdout")
    args = parser.parse_args(argv)
    # mujoco.mjx prints "Failed to import warp" on stdout; keep stdout one JSON object.
    from ttjax.robot.model import mjx_module

    mjx_module()
    import mujoco
    from ttjax.robot.limits import read_limits_file

    n_sub = args.substeps or int(read_limits_file()["substeps_per_policy_step"])
    dev = jax.devices()[0]
    rows = []
    for mode in args.modes:
        for batch in args.batch:
            try:
                rows.append(measure(mode, batch, n_sub, args.steps, args.repeats))
            except Exception as err:  # e.g. out of memory at the largest batch: report, go on
                rows.append({"mode": mode, "batch": batch, "error": f"{type(err).__name__}: {str(err)[:200]}"})
            print(json.dumps(rows[-1]), file=sys.stderr, flush=True)  # progress; stdout stays one JSON
    result = {"device": f"{dev.platform}: {getattr(dev, 'device_kind', '?')}", "n_devices": jax.device_count(),
              "host": platform.node(), "cpu_count": __import__("os").cpu_count(),
              "jax": jax.__version__, "mujoco": mujoco.__version__, "results": rows}
    print(json.dumps(result, indent=None if args.json else 1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
