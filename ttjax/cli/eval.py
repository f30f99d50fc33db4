"""`ttjax eval RUN [RUN ...]`: rallies in sim against simulated players (seed 000 H-K): Table 8
statistics, normalized rally length (App. J), who ended each rally, Figure 16/17 heatmaps."""

from __future__ import annotations

import json
from pathlib import Path

HELP = "evaluate rally policies: 50 rallies per player model, Table 8 stats, Fig 16/17 heatmaps"


def add_arguments(p):
    p.add_argument("runs", nargs="*", help="rally run folders (ttjax train output)")
    p.add_argument("--player", action="append", default=None,
                   help="player model (ball_tables name, or file:<player model>); repeat to cross-evaluate "
                        "(default: the player each run trained on)")
    p.add_argument("--rallies", type=int, default=50, help="rallies per evaluation (seed 000 H: 50)")
    p.add_argument("--max-robot-turns", type=int, default=100, help="a rally stops (ended_by 'cap') after this many")
    p.add_argument("--batch", type=int, default=256, help="robot turns simulated per vmapped batch")
    p.add_argument("--miss-probability", type=float, default=None,
                   help="simulated human's miss chance (default: by skill, ttjax/data/opponents.yaml)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--cell", default=None, metavar="FILE",
                   help="score the runs in the robot cell of this cell file (ttjax.cell, e.g. "
                        "experiments/cells/default.yaml) instead of their own sim; --player then picks the "
                        "cell's throw distribution (default: the cell file's)")
    p.add_argument("--export", default=None, metavar="DIR",
                   help="with --cell: score this export folder (ttjax export) the way the robot runs it: "
                        "onnxruntime and the numpy safety layer on the host, the cell in jit: hit and return "
                        "rates of --turns turns (no runs needed)")
    p.add_argument("--turns", type=int, default=512, help="with --export: robot turns (one throw each)")
    p.add_argument("--out", help="folder for eval.json, eval.md and heatmap PNGs")
    p.add_argument("--json", action="store_true", help="print the numbers as JSON")


def _check_player(spec: str) -> None:
    """A --player the env would refuse, refused before any run is loaded (as the env reads it)."""
    from ttjax import samplers
    from ttjax.errors import read_json, read_text

    kind, _, path = spec.partition(":")
    if kind == "file" and path:
        read_text(path, what="player model")
        samplers.distribution_from_file(path)
    elif kind == "recorded" and path:
        if not Path(path).is_dir():
            read_json(path, what="ball-state JSON")
        samplers.load_recorded(path)
    else:
        samplers.distribution(spec)


def run(args) -> int:
    from ttjax import eval as ev
    from ttjax.errors import InputError
    from ttjax.runs import atomic_write_text, write_json

    for flag in ("rallies", "max_robot_turns", "batch"):
        if getattr(args, flag) < 1:
            raise InputError(f"must be >= 1, got {getattr(args, flag)}", field="--" + flag.replace("_", "-"))
    for player in args.player or []:
        _check_player(player)
    cell_cfg = None
    if args.cell is not None:
        from ttjax.cell import config as cellcfg

        cell_cfg = cellcfg.load(args.cell)     # a bad cell file stops here, before anything is written
    if args.export is not None:
        if cell_cfg is None:
            raise InputError("--export needs --cell FILE", field="--export")
        from ttjax.cell.export_eval import evaluate_export

        res = evaluate_export(cell_cfg, args.export, cell_file=args.cell, player=(args.player or [None])[0],
                              turns=args.turns,
                              batch=args.batch, seed=args.seed)
        if args.out:
            write_json(Path(args.out) / "eval_export.json", res)
        print(json.dumps(res, indent=2))
        return 0
    if not args.runs:
        raise InputError("give at least one run folder (or --cell FILE --export DIR)", field="runs")
    ecfg = ev.EvalConfig(rallies=args.rallies, max_robot_turns=args.max_robot_turns, batch=args.batch,
                         seed=args.seed, human_miss_probability=args.miss_probability)
    models, trained_on = {}, []
    for r in args.runs:
        cfg, theta, norm, _ = ev.load_run(r)
        name = Path(r).resolve().name
        while name in models:
            name += "'"
        models[name] = (cfg, theta, norm)
        trained_on.append(cfg.player)
    env_of = None
    if cell_cfg is not None:
        from ttjax.cell import config as cellcfg
        from ttjax.cell.env import CellEnv

        players = args.player or [cell_cfg.throws.distribution]
        envs: dict = {}

        def env_of(player):
            if player not in envs:
                envs[player] = CellEnv(cell_cfg, file=args.cell, distribution=player)
            return envs[player]
    else:
        players = args.player or sorted(set(trained_on))
    result = ev.cross_evaluate(models, players, ecfg, args.out, env_of=env_of)
    if cell_cfg is not None:
        result["cell"] = {"file": args.cell, "ball": cell_cfg.ball.model, "hidden": cellcfg.hidden_report(cell_cfg)}
    if args.out:
        write_json(Path(args.out) / "eval.json", result)
        atomic_write_text(Path(args.out) / "eval.md", ev.markdown(result))
    if args.json:
        from ttjax.runs import _jsonable

        print(json.dumps(_jsonable(result), indent=2))
    else:
        print(ev.markdown(result), end="")
    return 0
