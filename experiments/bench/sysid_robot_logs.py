"""Joint logs to identify the robot from, with known hidden values: the robot cell (ttjax.cell.robot.CellRobot:
the MJCF on mjx.step with the default cell's hidden gains, damping, friction, delays and limits) or today's
`dynamics` mode (mjx.step of the MJCF, ttjax.sysid_robot.record.dynamics_log) with an injected known delay,
driven by the identification's command sequences, for `ttjax sysid-robot` and its bars
(experiments/bench/sysid_robot_bars.py reads them).

    python experiments/bench/sysid_robot_logs.py OUT_DIR [--source cell|dynamics] [--episodes N]
        [--duration S] [--seed K] [--delay-ms D1,...,D8 (dynamics)] [--cell FILE (cell)]

Writes OUT_DIR/joints.csv (the fit's log: fit_servo's smooth random + per-joint step sequences, made safe
by the safety layer, from rest at home), OUT_DIR/steps.csv (one small velocity step per joint at the
reference pose, ttjax.sysid_robot.steps) and OUT_DIR/hidden.json (the cell's hidden values: what the
fit must recover). The cell's controller takes the command at its 4 ms tick (every 3rd robot step of
1/750 s) as in CellEnv; the log holds q, qd at each tick and the command taken then (recorders.joint_ticks).
Runs on an accelerator (mjx.step); on a 2-core CPU 32 episodes of 2.4 s take ~10 minutes.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import jax
import numpy as np


def cell_robot(overrides=None, cell=None):
    from ttjax.cell import config as cellcfg
    from ttjax.cell.robot import CellRobot
    from ttjax.robot import default_limits

    cfg = cellcfg.load(cell, overrides or None)
    hidden = cellcfg.hidden_values(cfg)
    return CellRobot(hidden, cfg.robot.dt_s, default_limits(), tick_steps=cfg.log_every_steps), hidden, cfg


def run_cell(rob, cmds: np.ndarray):
    """(q, qd) (E, T, 8) at each control tick of the cell driven by cmds (E, T, 8), one per tick."""
    return rob.drive(cmds)


def main(argv=None) -> int:
    from ttjax.robot import default_limits, home_q
    from ttjax.robot.joint_log import write_joint_log
    from ttjax.sysid_robot import record, steps

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out", type=Path)
    ap.add_argument("--episodes", type=int, default=24, help="smooth random sequences (plus 8 step sequences)")
    ap.add_argument("--duration", type=float, default=2.4)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--source", choices=("cell", "dynamics"), default="cell")
    ap.add_argument("--delay-ms", default="12,8,15,10,20,7,13,18", help="dynamics: the injected delays")
    ap.add_argument("--backend", choices=("mjx", "mujoco"), default="mjx",
                    help="dynamics: mjx.step or the same MJCF and step in plain MuJoCo (C speed on a CPU)")
    ap.add_argument("--extra-steps", default="", metavar="F1,F2,...",
                    help="one more single-joint step sequence per joint at each fraction of the speed limit")
    ap.add_argument("--extra-stairs", default="", metavar="B1,B2,...",
                    help="one more single-joint staircase sequence per joint at each base fraction of the speed limit "
                         "(ttjax.sysid_robot.record.staircase: small steps while moving)")
    ap.add_argument("--cell", type=Path, default=None,
                    help="cell: the cell file (default experiments/cells/default.yaml), e.g. experiments/cells/seed1.yaml")
    ap.add_argument("--cell-set", action="append", default=[], metavar="KEY=VALUE",
                    help="cell: an override of the default cell file (e.g. robot.hidden.frictionloss=[0,0,0,0,0,0,0,0])")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()
    lim, q0 = default_limits(), home_q()
    if args.source == "cell":
        rob, hidden, cfg = cell_robot(args.cell_set, args.cell)
        tick = cfg.recorder.joint_log_dt_s
        run = lambda c: run_cell(rob, c)  # noqa: E731
        robot_dt = rob.dt_s
    else:
        tick, n_sub = record.TICK_S, 3
        delay = np.asarray([float(v) for v in args.delay_ms.split(",")]) * 1e-3
        hidden = {"delay_ms": delay * 1e3, "kv_scale": np.ones(8)}

        def run(c):
            lg = record.dynamics_log(c, q0, delay_s=delay, dt_s=tick, n_substeps=n_sub, backend=args.backend)
            return lg.q, lg.qd
        robot_dt = tick / n_sub
    extra = tuple(float(v) for v in args.extra_steps.split(",") if v)
    stairs = tuple(float(v) for v in args.extra_stairs.split(",") if v)
    cmds = record.commands(lim, q0, args.seed, args.episodes, args.duration, dt_s=tick, extra_step_fractions=extra,
                           extra_stair_fractions=stairs)
    q, qd = run(cmds)
    t = np.broadcast_to(np.arange(cmds.shape[1]) * tick, cmds.shape[:2])
    args.out.mkdir(parents=True, exist_ok=True)
    write_joint_log(args.out / "joints.csv", t, cmds, q, qd)
    sc = steps.step_commands(lim, tick)
    sq, sqd = run(sc)
    write_joint_log(args.out / "steps.csv", np.broadcast_to(np.arange(sc.shape[1]) * tick, sc.shape[:2]), sc, sq, sqd)
    (args.out / "hidden.json").write_text(json.dumps(
        {"hidden": {k: np.asarray(v).tolist() for k, v in hidden.items()}, "source": args.source, "tick_s": tick,
         "robot_dt_s": robot_dt,
         "episodes": int(cmds.shape[0]), "extra_steps": list(extra), "extra_stairs": list(stairs), "cell_set": args.cell_set,
         "cell": None if args.cell is None else str(args.cell), "duration_s": args.duration, "seed": args.seed,
         "device": str(jax.devices()[0]), "wall_s": time.perf_counter() - t0}, indent=1))
    print(f"{args.out}: {cmds.shape[0]} episodes, {time.perf_counter() - t0:.0f} s on {jax.devices()[0]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
