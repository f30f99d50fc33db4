"""Time `ttjax sysid`'s loop on a recorded set (default: the 300 rig_a throws): load, segment,
search, final evaluation; prints wall and CPU seconds (JSON with --json). Runs on CPU or GPU."""

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", default=str(REPO / "data" / "rig_a.csv"))
    ap.add_argument("--frame", default="world", choices=("world", "auto"))
    ap.add_argument("--search-trajectories", type=int, default=32)
    ap.add_argument("--max-rounds", type=int, default=6)
    ap.add_argument("--contacts-per-step", type=int, default=None,
                    help="contacts resolved inside one fit step (default: LoopConfig's choice from the data)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--no-cache", action="store_true",
                    help="no persistent XLA cache (a cold run: every fit kernel compiled)")
    args = ap.parse_args()
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from ttjax.sysid import use_cpu_cores

    n_dev = use_cpu_cores()
    import jax

    from ttjax.sysid import frame, io, loop, segment

    cache = None if args.no_cache else loop.use_compilation_cache()
    load0 = os.getloadavg()[0]

    t0, c0 = time.perf_counter(), time.process_time()
    traj, _ = io.split_at_gaps(io.load_csv(args.data))        # as `ttjax sysid` does
    seg = segment.segment(traj)
    if args.frame == "auto":
        traj, seg, _ = frame.to_world(traj, seg)
    traj, seg, _ = segment.split_at_unmodelled(traj, seg)     # as `ttjax sysid` does
    config = loop.LoopConfig(search_trajectories=args.search_trajectories, max_rounds=args.max_rounds,
                             fit_contacts_per_step=args.contacts_per_step)
    problem = loop.prepare(traj, seg, config)
    res = loop.search(problem, config, log=lambda m: print(f"[{time.perf_counter() - t0:6.1f} s] {m}", file=sys.stderr, flush=True))
    out = {
        "device": f"{jax.devices()[0].platform}: {jax.devices()[0].device_kind}, {os.cpu_count()} CPU cores visible, "
                  f"{len(jax.devices())} XLA devices (asked {n_dev})",
        "data": args.data, "n_trajectories": traj.n_trajectories, "n_points": traj.n_points,
        "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
        "xla_cache": cache, "load_avg_1min_start_end": [load0, os.getloadavg()[0]],
        "effects": list(res["final"].effects), "noise_floor_m": seg.noise_floor_m,
        "baseline_holdout_rmse_m": res["baseline"].holdout_rmse, "final_holdout_rmse_m": res["final"].holdout_rmse,
        "baseline_forecast_rmse_m": res["baseline"].forecast_rmse, "final_forecast_rmse_m": res["final"].forecast_rmse,
    }
    print(json.dumps(out, indent=2) if args.json else out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
