"""`ttjax cell record`: run N episodes in the robot cell (ttjax.cell) with a policy and write what the
cell's recorders saw: ball.csv (`ttjax sysid`'s CSV) and joints.csv (ttjax.robot.joint_log).
`ttjax cell show`: the cell file's hidden values and their stated ranges."""

from __future__ import annotations

import json
from pathlib import Path

HELP = "the robot cell: record ball detections and joint logs of N episodes (record), show a cell file (show)"


def add_arguments(p):
    sub = p.add_subparsers(dest="cell_command", metavar="ACTION")
    sub.required = True
    r = sub.add_parser("record", help="run N cell episodes with a policy, write ball.csv and joints.csv")
    r.add_argument("--cell", default=None, help="cell file (default: experiments/cells/default.yaml)")
    r.add_argument("--run", default="scripted",
                   help="a rally run folder, 'scripted' (ttjax.scripted's hitter) or 'zero' (a still robot)")
    r.add_argument("--episodes", type=int, default=300)
    r.add_argument("--batch", type=int, default=64, help="episodes per vmapped batch")
    r.add_argument("--seed", type=int, default=0)
    r.add_argument("--out", required=True, help="folder for ball.csv, joints.csv, record.json, cell_truth.json")
    r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override a cell-file field")
    s = sub.add_parser("show", help="print the cell file's hidden values and stated ranges as JSON")
    s.add_argument("--cell", default=None)
    s.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")


def run(args) -> int:
    from ttjax.cell import config as cellcfg
    from ttjax.errors import InputError

    if args.cell_command == "record":          # flags first: loading the cell file draws with JAX
        for flag in ("episodes", "batch"):
            if getattr(args, flag) < 1:
                raise InputError(f"must be >= 1, got {getattr(args, flag)}", field=f"--{flag}")
        if args.run not in ("scripted", "zero") and not (Path(args.run) / "config.json").is_file():
            raise InputError("not a rally run folder (no config.json), nor 'scripted' or 'zero'", file=args.run,
                             field="--run")
    cfg = cellcfg.load(args.cell, args.set)       # a bad file stops here, before anything is written
    if args.cell_command == "show":
        print(json.dumps(cellcfg.hidden_report(cfg), indent=2))
        return 0
    import time

    import jax

    from ttjax.cell import env as cenv
    from ttjax.cell import recorders
    from ttjax.runs import write_json

    t0 = time.time()
    env = cenv.CellEnv(cfg, file=args.cell, record=True)
    ctl = recorders.controller_of(env, args.run)
    rec = recorders.record_episodes(env, ctl, args.episodes, jax.random.PRNGKey(args.seed),
                                    batch=min(args.batch, args.episodes))
    out = Path(args.out)
    info = recorders.write_recordings(rec, cfg.recorder, out, seed=args.seed)
    summary = {"cell": str(args.cell or cellcfg.DEFAULT_CELL), "policy": args.run, "episodes": args.episodes,
               "seed": args.seed, "valid_throws": int(rec.valid.sum()), "hits": int(rec.hit.sum()),
               "returns": int(rec.returned.sum()), "faults": int(rec.fault.sum()), "ball": env.ball.kind,
               "throw_spin": env.throw_spin, "wall_s": round(time.time() - t0, 1), **info}
    write_json(out / "record.json", summary)
    # The cell's truth, for whoever grades an identification; no training-side code reads this file.
    write_json(out / "cell_truth.json", cellcfg.hidden_report(cfg))
    print(json.dumps(summary, indent=2))
    return 0
