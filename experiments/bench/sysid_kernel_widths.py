"""What a `ttjax sysid` linearisation call costs against its tangent width, and whether a wide row is
cheaper in one kernel of its own width or in passes of a narrow one (the question behind Fitter's
per-width kernels: each costs a compile of ~10 s on 2 cores, a pass re-runs the primal and the
rest of the jvp that does not grow with the tangents).

On rig_a's first 32 trajectories under the superset model, with rig_a's final effects free
(table_friction, magnus_spin, table_restitution): the compiled Jacobian-and-Gauss-Newton kernel
(fit.Fitter's own) at each width, and the Jacobian-only kernel at the narrowest width, run in passes.
The variants are timed interleaved (one call of each per repetition), so a shared VM's drift hits
them alike; medians and quartiles in ms per call of 32 rows.

    python experiments/bench/sysid_kernel_widths.py --out experiments/bench/sysid_kernel_widths.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

HERE = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(HERE / "experiments" / "bench"))

from sysid_cli_speed import _cpu  # noqa: E402  (stdlib only: numpy is not loaded yet)

from ttjax.sysid import pin_host_numerics, use_cpu_cores  # noqa: E402

pin_host_numerics()
use_cpu_cores()

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from ttjax.sysid import effects as E  # noqa: E402
from ttjax.sysid import loop, pipeline  # noqa: E402
from ttjax.sysid.fit import TANGENT_BLOCK  # noqa: E402

EFFECTS = ("table_friction", "magnus_spin", "table_restitution")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(HERE / "data" / "rig_a.csv"))
    ap.add_argument("--rows", type=int, default=32)
    ap.add_argument("--widths", default="6,12,18")
    ap.add_argument("--repeats", type=int, default=30)
    ap.add_argument("--out", required=True, help="JSON file to write")
    args = ap.parse_args()
    traj, seg, applied, _ = pipeline._read(args.data, "world", None, "repair", "drop", None, 4)
    traj, seg, toss = pipeline._cut_unmodelled(traj, seg, applied, lambda s: None)
    pb = loop.prepare(traj, seg, loop.LoopConfig(fit_dt_s=loop.auto_fit_step(traj)), tosses=toss)
    f, rows = pb.fitter, args.rows
    data = jax.tree.map(lambda x: f._pad_points(np.asarray(x)[:rows]), pb.data)
    w = f._pad_points(pb.inlier[:rows], 0.0)
    shared = np.broadcast_to(pb.shared0, (rows, E.N_SHARED)).astype(np.float32)
    local = pb.local_init[:rows].astype(np.float32)
    fs, fl = E.free_masks(EFFECTS)
    free = np.flatnonzero(np.concatenate([fs, fl]))
    residual = E.make_residual(pb.spec, pb.fixed)
    scale = np.float32(pb.seg.noise_floor_m)

    def basis(k):
        b = np.zeros((rows, k, f.q + f.p), np.float32)
        for j in range(k):
            b[:, j, free[j % len(free)]] = 1.0
        return b

    def jacobian(shared_i, local_i, data_i, basis_i):
        z = jnp.concatenate([shared_i, local_i])
        flat = lambda zz: residual(zz[:f.q], zz[f.q:], data_i)  # noqa: E731
        return jax.vmap(lambda e: jax.jvp(flat, (z,), (e,)), out_axes=(None, -1))(basis_i)

    jac_kernel = jax.jit(jax.vmap(jacobian))
    calls, compile_s = {}, {}
    for k in [int(x) for x in args.widths.split(",")]:
        b = basis(k)
        calls[f"one_kernel_{k}"] = (lambda b=b: f._chunked(f._linearize_chunk, shared, local, data, w, b, static=(scale,)))
        calls[f"passes_of_{TANGENT_BLOCK}_{k}"] = (lambda b=b: [f._chunked(jac_kernel, shared, local, data,
                                                                            b[:, s:s + TANGENT_BLOCK])
                                                              for s in range(0, b.shape[1], TANGENT_BLOCK)])
    for name, call in calls.items():
        t0 = time.perf_counter()
        call()
        compile_s[name] = round(time.perf_counter() - t0, 2)
        print(f"{name}: compile and first call {compile_s[name]} s", flush=True)
    times = {name: [] for name in calls}
    for _ in range(args.repeats):
        for name, call in calls.items():
            t0 = time.perf_counter()
            call()
            times[name].append((time.perf_counter() - t0) * 1e3)
    result = {"data": Path(args.data).name, "rows_per_call": rows, "free_parameters": int(len(free)),
              "fit_step_s": pb.spec.dt_s, "n_steps": pb.spec.n_steps, "cpu": _cpu(), "xla_devices": len(jax.local_devices(backend="cpu")),
              "repeats": args.repeats, "compile_and_first_call_s": compile_s, "ms_per_call": {}}
    for name, ts in times.items():
        q1, med, q3 = np.percentile(ts, [25, 50, 75])
        result["ms_per_call"][name] = {"median": round(float(med), 1), "p25": round(float(q1), 1), "p75": round(float(q3), 1)}
        print(f"{name}: median {med:.1f} ms (p25 {q1:.1f}, p75 {q3:.1f})", flush=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
