"""`ttjax ball`: predict one ball trajectory (position, velocity, spin given) with the analytic
ball model; writes t,x,y,z,vx,vy,vz as CSV and, with --json, the flight's events on stdout."""

from __future__ import annotations

import argparse
import io
import json
import math
import sys

from ttjax.errors import InputError

HELP = "predict a ball trajectory (i-S2R model by default) and its table/net events"

_MAX_DURATION_S = 60.0
_MAX_DT_S = 0.05


def add_arguments(parser: argparse.ArgumentParser) -> None:
    vec = dict(nargs=3, type=float, metavar=("X", "Y", "Z"))
    parser.add_argument("--p0", required=True, help="initial ball centre, m (world frame: origin at "
                        "the table centre, z up, +y toward the opponent, robot end at y < 0)", **vec)
    parser.add_argument("--v0", required=True, help="initial velocity, m/s", **vec)
    parser.add_argument("--spin", default=[0.0, 0.0, 0.0], help="initial angular velocity, rad/s", **vec)
    parser.add_argument("--duration", required=True, type=float, metavar="S",
                        help=f"seconds to predict (at most {_MAX_DURATION_S:g}); stops early at the "
                        "floor or the net")
    parser.add_argument("--model", metavar="FILE", help="ball-model JSON (ttjax sysid output) "
                        "(default: the i-S2R model of seed 000 C.4)")
    parser.add_argument("--dt", type=float, metavar="S", help="integration step (default: the model's "
                        "dt_s; the i-S2R default keeps the path within 1 mm of the exact ODE)")
    parser.add_argument("--integrator", choices=("isr", "rk4"),
                        help="override the model's integrator (at the rally env's 4.44 ms step, isr is within 2.5 mm "
                             "of RK4 at 0.1 ms over 0.45 s of S2R-Oracle throws, rk4 within 0.01 mm)")
    parser.add_argument("--out", required=True, metavar="FILE.csv", help="trajectory CSV to write")
    parser.add_argument("--json", action="store_true", help="print the events as a JSON object on stdout")


def out_kind(args) -> str:
    return "file"


def _check_finite(name: str, values) -> None:
    for v in values:
        if not math.isfinite(v):
            raise InputError(f"must be finite numbers, got {values}", field=name)


def run(args) -> int:
    for name in ("p0", "v0", "spin"):
        _check_finite(f"--{name}", getattr(args, name))
    if not (math.isfinite(args.duration) and 0 < args.duration <= _MAX_DURATION_S):
        raise InputError(f"must be in (0, {_MAX_DURATION_S:g}] s, got {args.duration}", field="--duration")
    if args.dt is not None and not (math.isfinite(args.dt) and 0 < args.dt <= _MAX_DT_S):
        raise InputError(f"must be in (0, {_MAX_DT_S:g}] s, got {args.dt}", field="--dt")
    if not args.out.endswith(".csv"):
        raise InputError(f"must name a .csv file, got {args.out!r}", field="--out")

    import jax
    import numpy as np

    from ttjax import ball
    from ttjax.runs import atomic_write_text

    if args.model:
        model, params = ball.load_model(args.model)
        source = args.model
    else:
        model, params = ball.isr_model()
        source = ball.preset_source("isr")
    if args.integrator:
        model = model.replace(integrator=args.integrator)
    dt = float(args.dt if args.dt is not None else model.dt_s)
    n_steps = max(1, math.ceil(args.duration / dt - 1e-9))

    state0 = ball.BallState.make(args.p0, args.v0, args.spin)
    run_fn = jax.jit(ball.rollout, static_argnums=(0, 3))
    states, events = run_fn(model, params, state0, n_steps, dt)
    summary = ball.summarize_rollout(states, events, dt)
    rows = summary["end"]["step"] + 1

    t = dt * np.arange(rows)
    table = np.column_stack([t, np.asarray(states.pos)[:rows], np.asarray(states.vel)[:rows]])
    buf = io.StringIO()
    buf.write("t,x,y,z,vx,vy,vz\n")
    np.savetxt(buf, table, delimiter=",", fmt="%.7g")
    try:
        atomic_write_text(args.out, buf.getvalue())
    except OSError as err:
        raise InputError(f"cannot write {args.out}: {err.strerror}", field="--out") from None

    if args.json:
        summary.update({"csv": args.out, "dt_s": dt, "integrator": model.integrator,
                        "flight_terms": list(model.flight_terms), "table_impact": model.table_impact,
                        "model_source": source, "rows": int(rows)})
        print(json.dumps(summary))
    else:
        print(f"wrote {args.out} ({rows} rows, ended: {summary['end']['reason']} at "
              f"{summary['end']['t_s']:.3f} s, {len(summary['table_bounces'])} table bounce(s))")
    return 0
