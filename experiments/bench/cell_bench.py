"""Robot-cell (ttjax.cell.CellEnv) throughput: auto-reset policy steps/s at given batch sizes, as JSON.

Usage: python experiments/bench/cell_bench.py [--cell FILE] [--batches 1024,16384] [--steps 50]
   [--set ball.model=analytic] [--out FILE]
Each row: one lax.scan of --steps auto-reset policy steps of B cell envs (MJX robot, the cell's ball,
latency lines, safety layer, rewards; a smooth joint-varying command, not a policy), compile timed
apart (reset + the scan), best of --repeats runs after it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))


def measure(cell_file, overrides, batch: int, steps: int, repeats: int = 2) -> dict:
    import jax
    import jax.numpy as jnp

    from ttjax.cell import env as cenv
    from ttjax.cli.bench import time_open_loop

    env = cenv.from_file(cell_file, overrides)
    _, out, reset_s, compile_s, best = time_open_loop(
        env, batch, steps, repeats,
        lambda e: (e.done.sum(), e.metrics["physics_fault"].sum(), e.metrics["pass_through"].sum(),
                   e.metrics["hit"].sum(), e.metrics["ball_unresolved"].sum(), e.metrics["ball_windows"].sum(), e.metrics["ball_window_rounds"].mean(-1),
                   e.metrics["ball_window_substeps"].mean(-1), e.metrics["ball_windows"].max(-1)))
    done, faults, passes, hits, unresolved, windows, rounds, seq, chain = (float(jnp.sum(x)) for x in out)
    return {"batch": batch, "steps": steps, "ball": env.ball.kind, "robot_dt_s": env.sim_dt,
            "substeps": env.n_substeps, "policy_steps_per_s": batch * steps / best, "rollout_s": best,
            "reset_compile_s": round(reset_s, 2), "rollout_compile_plus_run_s": round(compile_s, 2),
            "episodes_done": done, "physics_faults": faults, "pass_throughs": passes, "hits": hits,
            "ball_unresolved": unresolved, "ball_windows_per_policy_step": windows / steps,
            "window_rounds_per_policy_step": rounds / steps,
            "window_substeps_in_sequence_per_policy_step": seq / steps,
            # the most windows one env took in a step (rounds above it: envs handed on, not chains)
            "max_windows_of_one_env_per_policy_step": chain / steps,
            "device": str(jax.devices()[0].device_kind)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cell", default=None)
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--batches", default="16384")
    p.add_argument("--steps", type=int, default=50)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--out", default=None)
    a = p.parse_args(argv)
    rows = []
    for b in (int(x) for x in a.batches.split(",")):
        try:
            r = measure(a.cell, a.set, b, a.steps, a.repeats)
        except Exception as err:  # e.g. out of memory at the largest batch: record it, go on
            r = {"batch": b, "error": f"{type(err).__name__}: {str(err)[:300]}"}
        rows.append(r)
        print(json.dumps(r), flush=True)
        if a.out:
            from ttjax.runs import write_json

            write_json(a.out, {"rows": rows, "cell": a.cell, "set": a.set})
    return 0


if __name__ == "__main__":
    sys.exit(main())
