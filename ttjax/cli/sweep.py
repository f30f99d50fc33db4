"""`ttjax sweep CONFIG --out DIR`: seeds x players (x learner presets) in one go.

The seeds of one (player, learner) are one vmapped training; seed selection per seed 000 C.1;
writes sweep.md, sweep.json and sweep.png.
"""

from __future__ import annotations

HELP = "train seeds x players (x learners) from a sweep config; table + PNG across players"


def add_arguments(parser) -> None:
    parser.add_argument("config", help="YAML sweep config, e.g. experiments/sweep_players.yaml")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field (dotted keys)")
    parser.add_argument("--out", required=True, help="output folder")


def check_out(args) -> None:
    from ttjax.cli import refuse_previous_run

    refuse_previous_run(args.out)


def run(args) -> int:
    from ttjax import distributed, trainers

    trainers.sweep(args.config, args.overrides, distributed.process_out_dir(args.out))
    print(f"outputs: {args.out}/sweep.md, sweep.json, sweep.png and one folder per learner/player")
    print((__import__("pathlib").Path(args.out) / "sweep.md").read_text())
    return 0
