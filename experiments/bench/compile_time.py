"""Trace / lower / XLA-compile / first-run seconds of the rally env's BGS update and evaluation
(servo, chain kinematics, CNN 976, 2 directions x 1 repeat x 110 steps, 4 evaluation episodes),
plus their numbers, so a compile-time change can be checked for speed and for identical results.

    JAX_PLATFORMS=cpu JAX_ENABLE_COMPILATION_CACHE=false python experiments/bench/compile_time.py [--json]
"""

import argparse
import json
import time

import jax
import numpy as np

from envs.rally import RallyConfig, RallyEnv
from ttjax import policies
from ttjax.cli.bench import device_name
from ttjax.learners import es
from ttjax.trainers import rally


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    args = ap.parse_args()
    env = RallyEnv(RallyConfig(robot_mode="servo", kinematics="chain", episode_steps=110,
                               ball_distribution="s2r_oracle"))
    fp = policies.flat(policies.cnn(), jax.random.PRNGKey(0))
    scale = rally.action_scale(env)
    cfg = es.ESConfig(n_directions=2, n_repeats=1, horizon=110)
    state = es.Strategy(cfg.resolved()).init(jax.random.PRNGKey(5), fp.theta0, 11)
    out = {"device": device_name(), "backend": jax.default_backend()}
    cases = [("evaluate", es.make_evaluate(env, fp, 110, scale, 4), (fp.theta0, state.obs_norm, jax.random.PRNGKey(3))),
             ("update", es.make_update(env, fp, cfg, scale), (state, jax.random.PRNGKey(4)))]
    for name, f, fargs in cases:
        t0 = time.perf_counter()
        traced = jax.jit(f).trace(*fargs)
        t1 = time.perf_counter()
        lowered = traced.lower()
        t2 = time.perf_counter()
        compiled = lowered.compile()
        t3 = time.perf_counter()
        res = jax.block_until_ready(compiled(*fargs))
        t4 = time.perf_counter()
        if name == "update":
            res = {**res[1], "theta_sum": np.asarray(res[0].theta, np.float64).sum()}
        out[name] = {"trace_s": t1 - t0, "lower_s": t2 - t1, "compile_s": t3 - t2, "first_run_s": t4 - t3,
                     "numbers": {k: float(v) for k, v in res.items()}}
    if args.json:
        print(json.dumps(out))
        return
    for name in ("evaluate", "update"):
        r = out[name]
        print(f"{name}: trace {r['trace_s']:.2f} s, lower {r['lower_s']:.2f} s, compile {r['compile_s']:.2f} s, "
              f"first run {r['first_run_s']:.2f} s; {r['numbers']}")


if __name__ == "__main__":
    main()
