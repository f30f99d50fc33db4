"""Ball-model benchmark: throughput (balls x steps / s) of batched rollouts with impacts on,
and the accuracy scan behind the i-S2R preset's default step (`ttjax ball`'s 1 mm rule).

    python experiments/bench/ball_cpu.py            # CPU: writes experiments/bench/ball_cpu.json
    python experiments/bench/ball_cpu.py --json     # also prints the JSON (GPU: ball_gpu.json)
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ttjax import ball
from ttjax.constants import TABLE_HALF_LENGTH_M, TABLE_HALF_WIDTH_M
from ttjax.runs import write_json

HERE = Path(__file__).resolve().parent


def device_string() -> str:
    d = jax.devices()[0]
    if d.platform == "cpu":
        return f"CPU, {os.cpu_count()} cores ({platform.processor() or platform.machine()}), jax {jax.__version__}"
    return f"{d.device_kind} ({d.platform}), jax {jax.__version__}"


def throws(n: int, seed: int = 0) -> ball.BallState:
    """Serves from the opponent half toward the robot (Table 9-like ranges), with spin."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-0.6, 0.6, n), rng.uniform(1.2, 1.6, n), rng.uniform(0.1, 0.4, n)])
    vel = np.column_stack([rng.uniform(-1, 1, n), -rng.uniform(4, 9, n), rng.uniform(0.5, 2.0, n)])
    spin = rng.normal(0, 60, (n, 3))
    return ball.BallState.make(pos.astype(np.float32), vel.astype(np.float32), spin.astype(np.float32))


def paddles(n: int, seed: int = 1) -> ball.Paddle:
    """A blade behind the robot's end line facing the incoming balls, sweeping forward."""
    rng = np.random.default_rng(seed)
    pos = np.column_stack([rng.uniform(-0.4, 0.4, n), np.full(n, -1.5), rng.uniform(0.1, 0.4, n)])
    rot = np.broadcast_to(np.array([[1, 0, 0], [0, 0, 1], [0, -1, 0]], np.float32), (n, 3, 3))  # normal +y
    vel = np.column_stack([np.zeros(n), rng.uniform(1, 4, n), rng.uniform(0, 1, n)])
    ang = rng.normal(0, 3, (n, 3))
    radius, half = ball.paddle_dimensions()
    f = lambda a: jnp.asarray(a, jnp.float32)
    return ball.Paddle(pos=f(pos), rot=f(rot), vel=f(vel), ang_vel=f(ang),
                       radius_m=f(np.full(n, radius)), half_thickness_m=f(np.full(n, half)))


def throughput(model, params, n_balls: int, n_steps: int, dt_s: float, with_paddle: bool, repeats: int) -> dict:
    if with_paddle:
        fn = jax.jit(jax.vmap(lambda s, p: ball.rollout(model, params, s, n_steps, dt_s, p)))
        args = (throws(n_balls), paddles(n_balls))
    else:
        fn = jax.jit(jax.vmap(lambda s: ball.rollout(model, params, s, n_steps, dt_s)))
        args = (throws(n_balls),)
    t0 = time.perf_counter()
    states, events = fn(*args)
    jax.block_until_ready(states)
    compile_s = time.perf_counter() - t0
    times, cpu_times = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
        cpu_times.append(time.process_time() - c0)
    best = min(times)
    ev = jax.tree.map(np.asarray, events)
    return {
        "balls": n_balls, "steps": n_steps, "dt_s": dt_s, "paddle": with_paddle,
        "integrator": model.integrator, "flight_terms": list(model.flight_terms),
        "table_impact": model.table_impact,
        "ball_steps_per_s": n_balls * n_steps / best, "best_s": best, "median_s": float(np.median(times)),
        # CPU seconds of this process (all its threads): robust to other jobs on a shared host.
        "ball_steps_per_cpu_s": n_balls * n_steps / min(cpu_times), "cpu_s": min(cpu_times),
        "first_call_s_incl_compile": compile_s,
        "events": {"table_bounces": int(ev.table_bounce.sum()), "net_hits": int(ev.net_hit.sum()),
                   "paddle_hits": int(ev.paddle_hit.sum()), "floor_hits": int(ev.floor_hit.sum()),
                   "unresolved_contact": int(ev.unresolved_contact.sum()), "nonfinite": int(ev.nonfinite.sum())},
    }


def _reference_with_bounce(params, p0, v0, t_eval):
    """solve_ivp (rtol 1e-10) of the i-S2R ODE with exact table-bounce events (restitution only)."""
    from scipy.integrate import solve_ivp

    g, kd, r, e = (float(params.gravity_mps2), float(params.drag_kd_per_m), float(params.radius_m),
                   float(params.table_restitution))

    def f(_, y):
        v = y[3:]
        return np.concatenate([v, [0, 0, -g] - kd * np.linalg.norm(v) * v])

    def touch(_, y):
        return y[2] - r
    touch.terminal, touch.direction = True, -1

    out = np.zeros((len(t_eval), 3))
    y, t, events = np.concatenate([p0, v0]).astype(float), 0.0, touch
    while True:
        mask = t_eval >= t
        sol = solve_ivp(f, (t, t_eval[-1]), y, t_eval=t_eval[mask], events=events, method="DOP853",
                        rtol=1e-10, atol=1e-12)
        idx = np.flatnonzero(mask)[: sol.y.shape[1]]
        out[idx] = sol.y[:3].T
        if sol.status != 1:
            return out
        y = sol.y_events[0][0].copy()
        t = float(sol.t_events[0][0])
        if abs(y[0]) <= TABLE_HALF_WIDTH_M and abs(y[1]) <= TABLE_HALF_LENGTH_M:
            y[5] = -e * y[5]
        else:
            events = None  # past the table edge: it falls on to the floor


def dt_scan(duration_s: float = 1.5) -> dict:
    """Max position error of the i-S2R update (float32, this code) against solve_ivp."""
    model, params = ball.isr_model()
    cases = [((0.0, 1.3, 0.3), (0.0, -12.0, 2.0)), ((0.5, 1.4, 0.4), (-1.0, -15.0, 1.5)),
             ((0.0, 1.2, 0.3), (0.0, -5.0, 1.0)), ((0.0, 1.2, 1.4), (1.0, -8.0, 3.0))]
    rows = []
    for dt in (0.0005, 0.00025, 0.0002, 0.000125, 0.0001):
        n = round(duration_s / dt)
        fn = jax.jit(jax.vmap(lambda s: ball.rollout(model, params, s, n, dt)[0].pos))
        pos = np.asarray(fn(ball.BallState.make(np.array([c[0] for c in cases], np.float32),
                                                np.array([c[1] for c in cases], np.float32))), np.float64)
        t = dt * np.arange(n + 1)
        errs = []
        for i, (p0, v0) in enumerate(cases):
            ref = _reference_with_bounce(params, np.array(p0), np.array(v0), t)
            above_floor = ref[:, 2] > -0.74  # compare until the ball reaches the floor
            errs.append(float(np.abs(pos[i][above_floor] - ref[above_floor]).max()))
        rows.append({"dt_s": dt, "max_err_m": max(errs), "per_throw_err_m": errs})
    chosen = max((r for r in rows if r["max_err_m"] < 1e-3), key=lambda r: r["dt_s"], default=None)
    return {"duration_s": duration_s, "throws": [{"p0": c[0], "v0": c[1]} for c in cases], "rows": rows,
            "largest_dt_within_1mm_s": chosen["dt_s"] if chosen else None, "preset_dt_s": model.dt_s}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--balls", type=int, nargs="+", default=[4096])
    ap.add_argument("--steps", type=int, default=500)
    ap.add_argument("--dt", type=float, default=0.002, help="step, s (the envs' substep scale)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--no-dt-scan", action="store_true", help="skip the accuracy scan")
    ap.add_argument("--out", help="result file (default ball_cpu.json on CPU, ball_gpu.json otherwise)")
    ap.add_argument("--json", action="store_true", help="print the result JSON on stdout")
    args = ap.parse_args(argv)

    on_cpu = jax.devices()[0].platform == "cpu"
    load0 = os.getloadavg()[0]
    out = Path(args.out) if args.out else HERE / ("ball_cpu.json" if on_cpu else "ball_gpu.json")
    isr_model, isr_params = ball.isr_model()
    gao_model, gao_params = ball.gao_model()
    runs = []
    for n in args.balls:
        runs.append(throughput(isr_model, isr_params, n, args.steps, args.dt, True, args.repeats))
        runs.append(throughput(isr_model, isr_params, n, args.steps, args.dt, False, args.repeats))
        runs.append(throughput(gao_model, gao_params, n, args.steps, args.dt, True, args.repeats))
        print(f"[ball bench] {n} balls: " + ", ".join(
            f"{r['integrator']}{'+paddle' if r['paddle'] else ''} {r['ball_steps_per_s']:.3g}" for r in runs[-3:]),
            file=sys.stderr)
    result = {"device": device_string(),
              "load_average_1min_at_start": load0, "load_average_1min_at_end": os.getloadavg()[0],
              "note": "CPU timings on a 2-core machine shared with other jobs: the load average says how shared", "command": " ".join(["python", "experiments/bench/ball_cpu.py"] + (argv or sys.argv[1:])),
              "date_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()), "throughput": runs}
    if not args.no_dt_scan:
        result["dt_scan"] = dt_scan()
    write_json(out, result)
    if args.json:
        print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
