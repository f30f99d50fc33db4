"""The i-S2R ball integrator at the rally env's physics step: its error against RK4 at a fine step.

The rally env steps the ball at its physics step (4/900 s = 4.44 ms: 3 substeps per 75 Hz policy
step), with the ball model's own integrator (the i-S2R model's "isr" step; trained policies keep
it). Here 256 S2R-Oracle throws (ttjax.samplers, seed 3) fly 0.45 s under the i-S2R model (table
bounces included) at 4.44 ms with "isr" and with "rk4", against RK4 at 0.1 ms; writes
experiments/bench/ball_integrator_env_dt.json. CPU: .venv/bin/python experiments/bench/ball_integrator_env_dt.py
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import jax
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from ttjax import ball, samplers  # noqa: E402
from ttjax.runs import write_json  # noqa: E402

DURATION_S = 0.45
ENV_DT_S = 4.0 / 900
FINE = 44                      # 0.101 ms


def main() -> int:
    model, params = ball.isr_model()
    boxes = samplers.distribution("s2r_oracle")
    keys = jax.random.split(jax.random.PRNGKey(3), 256)
    th = jax.vmap(lambda k: samplers.sample_throw(k, boxes, model, params, 16))(keys)
    ok = np.asarray(th.valid)
    s0 = ball.BallState(pos=th.pos_m, vel=th.vel_mps, spin=th.spin_radps)
    n = int(round(DURATION_S / ENV_DT_S))

    def positions(m, dt, steps):
        return np.asarray(jax.vmap(lambda s: ball.rollout(m, params, s, steps, dt)[0].pos)(s0))

    rk4 = dataclasses.replace(model, integrator="rk4")
    ref = positions(rk4, ENV_DT_S / FINE, n * FINE)[:, ::FINE]
    out = {"what": __doc__.splitlines()[0], "device": "CPU", "throws": int(ok.sum()), "duration_s": DURATION_S,
           "env_dt_s": ENV_DT_S, "reference": f"rk4 at {ENV_DT_S / FINE * 1e3:.3f} ms"}
    for name, m in (("isr", model), ("rk4", rk4)):
        err = np.linalg.norm(positions(m, ENV_DT_S, n) - ref, axis=-1)[ok] * 1e3
        worst = err.max(axis=1)
        out[name] = {"max_err_mm_median": float(np.median(worst)), "max_err_mm_p90": float(np.percentile(worst, 90)),
                     "max_err_mm_max": float(worst.max())}
    write_json(Path(__file__).with_name("ball_integrator_env_dt.json"), out)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
