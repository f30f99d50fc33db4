"""`ttjax human-model`: a player's throw distribution (seed 000 Table 1 form) from recorded data,
and how recorded ball states compare with Table 1's players and Table 9's distributions."""

from __future__ import annotations

import json
from pathlib import Path

HELP = "estimate a player model (Table 1 form) from recordings; compare recordings with Table 1/9"

DEFAULT_STATES = Path(__file__).resolve().parents[2] / "data" / "real" / "deepmind_ball_states"


def add_arguments(p):
    sub = p.add_subparsers(dest="action", metavar="ACTION")
    sub.required = True
    e = sub.add_parser("estimate", help="write a player model: one INPUT per round (D_0, dD_1, ...)")
    e.add_argument("inputs", nargs="+", help="ball-state JSON (deepmind_ball_states layout) or trajectory CSV "
                                             "(traj_id,t,x,y,z); each file is one round")
    e.add_argument("--player", required=True, help="name of the player model (prefix of its M_i/D_i entries)")
    e.add_argument("--out", required=True, help="YAML file to write (loadable by ttjax.samplers)")
    e.add_argument("--coverage", type=float, default=0.98, help="central share each range keeps (1 = min/max)")
    e.add_argument("--ball-model", help="ball model JSON (ttjax sysid) to fly ball states to their landing")
    e.add_argument("--json", action="store_true", help="print the estimated ranges as JSON")
    c = sub.add_parser("compare", help="recorded states vs Table 1 players and Table 9 distributions (table + PNG)")
    c.add_argument("--states", nargs="*", help="ball-state JSON files (default: data/real/deepmind_ball_states/*.json)")
    c.add_argument("--trajectories", nargs="*", default=[], help="trajectory CSVs to include")
    c.add_argument("--out", required=True, help="folder for comparison.md/.json/.png and the player model")
    c.add_argument("--coverage", type=float, default=0.98, help="central share each range keeps (1 = min/max)")
    c.add_argument("--ball-model", help="ball model JSON (ttjax sysid) for the landings")
    c.add_argument("--json", action="store_true", help="print the comparison as JSON")


def out_kind(args) -> str:
    return "file" if args.action == "estimate" else "dir"


def _throws(path, ball_model):
    from ttjax import human_models as hm
    from ttjax.errors import InputError

    path = Path(path)
    if path.suffix == ".json":
        return hm.throws_from_ball_states(path, ball_model)
    if path.suffix == ".csv":
        return hm.throws_from_trajectories(path)
    raise InputError("expected a .json ball-state file or a .csv trajectory file", file=str(path))


def run(args) -> int:
    from ttjax import human_models as hm
    from ttjax.runs import atomic_write_text, write_json

    ball_model = None
    if args.ball_model:
        from ttjax.ball import load_model

        ball_model = load_model(args.ball_model)
    if args.action == "estimate":
        rounds = [_throws(p, ball_model) for p in args.inputs]
        ranges = [hm.estimate(r, args.coverage) for r in rounds]
        path = hm.write_player_model(args.out, args.player, ranges,
                                     [f"round {i}: {p} ({len(r)} throws)" for i, (p, r) in enumerate(zip(args.inputs, rounds))])
        if args.json:
            print(json.dumps({"out": str(path), "rounds": ranges}, indent=2))
        else:
            print(f"wrote {path} ({len(rounds)} round(s))")
        return 0
    states = args.states if args.states else sorted(str(p) for p in DEFAULT_STATES.glob("*.json"))
    datasets = {Path(p).stem: _throws(p, ball_model) for p in list(states) + list(args.trajectories)}
    if len(datasets) > 1:
        datasets["all"] = hm.merge(*datasets.values())
    out = Path(args.out)
    result = hm.compare(datasets, coverage=args.coverage)
    write_json(out / "comparison.json", result)
    atomic_write_text(out / "comparison.md", hm.comparison_markdown(result))
    hm.comparison_figure(datasets, out / "comparison.png")
    pm = hm.write_player_model(out / "player_model.yaml", "recorded", [result["estimates"][n] for n in datasets
                                                                        if n != "all"],
                               [f"round {i}: {n}" for i, n in enumerate(d for d in datasets if d != "all")])
    if args.json:
        print(json.dumps(result, indent=2, default=float))
    else:
        print((out / "comparison.md").read_text())
        print(f"wrote {out}/comparison.md, comparison.json, comparison.png, {pm.name}")
    return 0
