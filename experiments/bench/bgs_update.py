"""Wall time of one BGS update on the rally env: ask + N x 2 x m rollouts of `horizon` steps + tell,
one jit; the paper size (seed 000 Table 3 "Simulation": 200 x 2 x 15 x 200 = 1.2M env steps).

    python experiments/bench/bgs_update.py --mode servo --json          # paper size (GPU)
    python experiments/bench/bgs_update.py --mode dynamics --json
    python experiments/bench/bgs_update.py --mode servo --seeds 3 --players 5 --json   # 15 runs
    python experiments/bench/bgs_update.py --mode servo --kinematics chain --json
    python experiments/bench/bgs_update.py --mode servo --directions 4 --repeats 1 --horizon 20  # CPU smoke

Prints the median of `--updates` timed updates after one compile call, and a line
"N.NNN s per update (<device>, <mode>)" for experiments/bench/RESULTS.md. With --players > 1 the
time is that of one update of every run of a sweep (players x seeds in one vmapped update, or
with --loop-players one compiled update per player, run one after another). env steps count the
budget N x 2 x m x horizon as Table 3 does; rollouts stop early once every episode of the batch
is done, so `episode_steps_mean` (the mean episode length) says how much of it was played.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

import jax
import numpy as np

PLAYERS = ("player1_M0", "player2_M0", "player3_M0", "player4_M0", "player5_M0")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mode", choices=("servo", "dynamics"), default="servo")
    ap.add_argument("--preset", default="bgs_sim", help="es_presets.yaml preset (sizes default to it)")
    ap.add_argument("--directions", type=int, default=None)
    ap.add_argument("--repeats", type=int, default=None)
    ap.add_argument("--horizon", type=int, default=None)
    ap.add_argument("--policy", choices=("cnn", "mlp"), default="cnn")
    ap.add_argument("--seeds", type=int, default=1, help="seeds vmapped in one update")
    ap.add_argument("--players", type=int, default=1, help="players (Table 1 M_0 of players 1..5)")
    ap.add_argument("--loop-players", action="store_true",
                    help="one compiled update per player, run one after another (default: players x "
                         "seeds vmapped in one update, as `ttjax sweep` does)")
    ap.add_argument("--kinematics", choices=("mjx", "chain"), default="mjx",
                    help="paddle pose by mjx.kinematics or by the plain-array chain (envs.rally)")
    ap.add_argument("--updates", type=int, default=5, help="timed updates (median reported)")
    ap.add_argument("--json", action="store_true", help="print one JSON object")
    # The speed switches are config fields (learner.speed, speed, env.speed): these options set them.
    ap.add_argument("--compact", default=None, metavar="FRACTION:STAGES[:MORE_ABOVE]",
                    help="es.make_batch_rollout: a batch goes on at 1/FRACTION of its size, STAGES times, and "
                         "once more while a stage holds MORE_ABOVE episodes or more (learner.speed.compact_fraction, "
                         "compact_stages, compact_more_above; default 8:1:8192; 2:6 halves a paper-size batch "
                         "down to 94 episodes; 8:1:inf is one compaction whatever the batch)")
    ap.add_argument("--no-group", action="store_true",
                    help="the first stage steps every episode with its own weights (learner.speed.compact_group "
                         "false; default: the m repeats of one perturbation as a group)")
    ap.add_argument("--vmap-lanes", action="store_true",
                    help="runs (seeds, players) as a vmap of the one-run update (speed.lanes_one_batch false; "
                         "default: their episodes in one batch, es.make_lanes_update)")
    ap.add_argument("--chain-matmul", action="store_true",
                    help="the robot chain's 3x3 products by `@` on any backend (env.speed.chain_products "
                         "matmul; default auto: broadcast sums off the CPU, `@` on the CPU)")
    ap.add_argument("--unroll-impacts", action="store_true",
                    help="unroll the ball step's loop over contacts (env.speed.unroll_impacts true)")
    ap.add_argument("--init-from", default="", metavar="RUN",
                    help="start every lane from this rally run folder's policy and normaliser (a trained "
                         "policy plays longer episodes than the random init, so its update costs more)")
    ap.add_argument("--profile", default="", metavar="DIR",
                    help="after the timed updates, trace 2 more with jax.profiler into DIR and add the "
                         "device's kernel summary (per update: launches, busy time, the top kernels)")
    args = ap.parse_args(argv)

    from ttjax import config, policies
    from ttjax.errors import InputError
    from ttjax.learners import es
    from ttjax.trainers import rally

    learner_speed = {}
    if args.compact:
        try:
            parts = args.compact.split(":")
            if len(parts) not in (2, 3):
                raise ValueError
            learner_speed.update(compact_fraction=int(parts[0]), compact_stages=int(parts[1]))
            if len(parts) == 3:
                learner_speed["compact_more_above"] = float(parts[2])
        except ValueError:
            ap.error(f"--compact: expected FRACTION:STAGES[:MORE_ABOVE] (integers; MORE_ABOVE may be inf), "
                     f"got {args.compact!r}")
    if args.no_group:
        learner_speed["compact_group"] = False
    env_speed = {**({"chain_products": "matmul"} if args.chain_matmul else {}),
                 **({"unroll_impacts": True} if args.unroll_impacts else {})}
    overrides = {k: v for k, v in (("n_directions", args.directions), ("n_repeats", args.repeats),
                                   ("horizon", args.horizon)) if v is not None}
    try:   # validated as a YAML config's fields are
        speed = config.from_dict(es.ESSpeed, learner_speed, file="--compact", prefix="learner.speed.")
        train_speed = config.from_dict(rally.TrainSpeed, {"lanes_one_batch": not args.vmap_lanes}, prefix="speed.")
    except InputError as err:
        ap.error(str(err))
    learner = es.ESConfig(preset=args.preset, speed=speed, **overrides)
    resolved = learner.resolved()
    seeds = list(range(args.seeds))
    env = {"robot_mode": args.mode, "episode_steps": resolved.horizon, "kinematics": args.kinematics,
           **({"speed": env_speed} if env_speed else {})}
    players = list(PLAYERS[:args.players])
    cfg = rally.RallyConfig(player=players[0], env=env, policy=policies.PolicyConfig(kind=args.policy),
                            learner=learner, speed=train_speed)
    batch = None if args.loop_players else rally.build_player_batch(cfg, players, len(seeds), learner)
    if batch is not None:
        built = [(batch, [s for _ in players for s in seeds])]
    else:
        built = [(rally.build_group(cfg, p, learner), seeds) for p in players]
    groups, states, compile_s = [], [], []
    for g, lanes in built:
        st = rally.init_states(g, lanes, args.init_from)
        keys = rally.seed_keys(lanes)["train"]
        t0 = time.perf_counter()
        st, _ = g.update(st, keys)
        jax.block_until_ready(st.theta)
        compile_s.append(time.perf_counter() - t0)
        groups.append((g, keys))
        states.append(st)

    def one_update():
        """One update of every group (the sweep's runs), waited for; the last group's metrics."""
        for i, (g, keys) in enumerate(groups):
            states[i], m = g.update(states[i], keys)
        jax.block_until_ready([s.theta for s in states])
        return m

    times, metrics = [], None
    for _ in range(args.updates):
        t0 = time.perf_counter()
        metrics = one_update()
        times.append(time.perf_counter() - t0)
    med = statistics.median(times)
    prof = profile_summary(one_update, args.profile, repeats=2) if args.profile else None
    d = jax.devices()[0]
    device = getattr(d, "device_kind", d.platform) if d.platform != "cpu" else f"CPU, {os.cpu_count()} cores"
    steps = resolved.env_steps_per_update * len(seeds) * len(players)
    out = {"mode": args.mode, "device": device, "preset": args.preset, "policy": args.policy,
           "n_params": groups[0][0].flat.dim, "n_directions": resolved.n_directions,
           "n_repeats": resolved.n_repeats, "horizon": resolved.horizon, "seeds": len(seeds),
           "players": len(players), "players_vmapped": batch is not None,
           "kinematics": args.kinematics,
           "compact": f"{speed.compact_fraction}:{speed.compact_stages}:{speed.compact_more_above:g}",
           "group": speed.compact_group, "lanes_one_batch": train_speed.lanes_one_batch,
           "chain_matmul": args.chain_matmul, "unroll_impacts": args.unroll_impacts,
           "speed": groups[0][0].speed,     # by config section, as a run's summary.json has it
           "env_steps_per_update": steps, "compile_s": compile_s,
           "update_s_median": med, "update_s": times, "env_steps_per_s": steps / med,
           "episode_steps_mean": float(np.mean(metrics["episode_steps"])),
           # per run (seed x player lane): the steps its while loop needed; vmapped runs share one loop,
           # which runs for the largest of these
           "episode_steps_max": np.asarray(metrics["episode_steps_max"]).reshape(-1).astype(int).tolist(),
           "fault_frac": float(np.mean(metrics["fault_frac"])),
           "init_from": args.init_from or None, "profile": prof,
           "peak_device_bytes": (d.memory_stats() or {}).get("peak_bytes_in_use") if hasattr(d, "memory_stats") else None}
    line = (f"{med:.3f} s per update ({device}, {args.mode}, {resolved.n_directions}x2x{resolved.n_repeats}x"
            f"{resolved.horizon} = {steps} env steps, seeds {len(seeds)}, players {len(players)}, "
            f"kinematics {args.kinematics})")
    if args.json:
        print(json.dumps({**out, "line": line}))
    else:
        print(line)
        print(f"compile {compile_s} s; {steps / med:.3e} env steps/s", file=sys.stderr)
    return 0


def profile_summary(fn, log_dir: str, repeats: int = 2, top: int = 25) -> dict:
    """Run `fn` `repeats` times under jax.profiler (a Perfetto trace in `log_dir`) and summarise the
    device's events: per call, the kernel launches and the busy time (sum of kernel durations; the
    union over streams is not taken), and the `top` kernels by total time with their counts."""
    import collections
    import glob
    import gzip

    t0 = time.perf_counter()
    with jax.profiler.trace(log_dir, create_perfetto_trace=True):
        for _ in range(repeats):
            fn()
    wall = (time.perf_counter() - t0) / repeats
    paths = sorted(glob.glob(os.path.join(log_dir, "**", "perfetto_trace.json.gz"), recursive=True))
    if not paths:
        return {"error": f"no perfetto_trace.json.gz under {log_dir}", "wall_s_per_call": wall}
    with gzip.open(paths[-1], "rt") as f:
        trace = json.load(f)
    events = trace["traceEvents"] if isinstance(trace, dict) else trace
    names = {e["pid"]: e.get("args", {}).get("name", "") for e in events
             if e.get("ph") == "M" and e.get("name") == "process_name"}
    device = {pid for pid, n in names.items() if "/device:" in n and "CPU" not in n.upper()}
    kernels = [e for e in events if e.get("ph") == "X" and e.get("pid") in device]
    by = collections.defaultdict(lambda: [0, 0.0])
    for e in kernels:
        k = by[e.get("name", "?")]
        k[0] += 1
        k[1] += float(e.get("dur", 0.0))
    busy_us = sum(v[1] for v in by.values())
    rows = sorted(by.items(), key=lambda kv: -kv[1][1])[:top]
    return {"trace": paths[-1], "processes": sorted(set(names.values()))[:40],
            "device_processes": sorted(names[p] for p in device),
            "wall_s_per_call": wall, "launches_per_call": len(kernels) / repeats,
            "busy_s_per_call": busy_us / 1e6 / repeats,
            "mean_kernel_us": busy_us / max(len(kernels), 1),
            "top": [{"name": n[:120], "per_call": c / repeats, "s_per_call": t / 1e6 / repeats,
                     "mean_us": t / max(c, 1)} for n, (c, t) in rows]}


if __name__ == "__main__":
    sys.exit(main())
