"""What one mjx.step of the cell's ball model costs, by batch size and solver setting, as JSON.

The contact-gated ball (ttjax/cell/ball_gated.py) spends its time in windows: mjx.steps of a compact
batch, one after another. This times `MjxBall.step` over one 1.6 ms window (128 substeps at the
12.5 us default) for a batch of balls pressed into the table (a contact active in every env, so the
solver works), and reports seconds per substep. If the time per substep barely grows with the batch,
the windows are bound by the step's latency (kernel launches, the Newton loop's host round trips),
not by the arithmetic.

Usage: python experiments/bench/cell_ball_substep.py [--batches 64,1024,4096] [--set solver_iterations=2]...
       [--repeats 3] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

WINDOW_S = 1.6e-3


def measure(overrides: dict, batch: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from ttjax.cell.ball_mjx import MjxBall, MjxBallParams

    params = MjxBallParams().replace(**overrides)
    ball = MjxBall(params)
    rng = np.random.default_rng(0)
    r = params.ball_radius_m
    pos = np.stack([rng.uniform(-0.5, 0.5, batch), rng.uniform(-1.0, 1.0, batch), np.full(batch, r + 1e-4)], 1)
    vel = np.stack([rng.normal(0, 0.5, batch), rng.normal(0, 2.0, batch), rng.uniform(-4.0, -1.0, batch)], 1)
    spin = rng.normal(0, 50.0, (batch, 3))
    ppos = np.tile([0.0, -3.0, 0.5], (batch, 1))
    prot = np.broadcast_to(np.eye(3), (batch, 3, 3))
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731

    def one(p, v, w, pp, pr):
        st = ball.init(p, v, w, pp, pr)
        st, ev = ball.step(st, pp, pr, pp, pr, WINDOW_S)
        return MjxBall.ball(st)[1], ev.table_bounce

    fn = jax.jit(jax.vmap(one))
    args = (f(pos), f(vel), f(spin), f(ppos), f(prot))
    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    compile_s = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        v, bounced = jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    n_sub = int(np.ceil(WINDOW_S / params.dt_s - 1e-9))
    return {"batch": batch, "set": overrides, "substeps": n_sub, "window_s": best, "s_per_substep": best / n_sub,
            "env_substeps_per_s": batch * n_sub / best, "bounced_frac": float(np.mean(np.asarray(bounced))),
            "compile_plus_run_s": round(compile_s, 2), "device": str(jax.devices()[0].device_kind)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--batches", default="64,1024,4096")
    p.add_argument("--set", action="append", default=[], help="MjxBallParams field=value (a number)")
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    from ttjax.cell.ball_mjx import MjxBallParams

    base = MjxBallParams()
    over = {k: type(getattr(base, k))(float(v)) for k, v in (x.split("=", 1) for x in a.set)}
    rows = []
    for b in (int(x) for x in a.batches.split(",")):
        rows.append(measure(over, b, a.repeats))
        print(json.dumps(rows[-1]), flush=True)
    if a.out:
        from ttjax.runs import write_json

        write_json(a.out, {"what": __doc__.splitlines()[0], "rows": rows})
    return 0


if __name__ == "__main__":
    sys.exit(main())
