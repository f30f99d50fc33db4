"""`ttjax train CONFIG --out DIR`: train a task from a YAML config in experiments/.

Dispatches on the config's `task:` key to `ttjax.trainers.<task>.train`; `--resume DIR`
continues a killed run from its last checkpoint.
"""

from __future__ import annotations

HELP = "train a policy from a YAML config (task: rally | stroke); --resume continues a run"


def add_arguments(parser) -> None:
    parser.add_argument("config", help="YAML config, e.g. experiments/rally_oracle.yaml")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field (dotted keys, e.g. learner.n_directions=8)")
    parser.add_argument("--out", required=True, help="run folder (metrics.csv, tb/, checkpoints/, summary.json)")
    parser.add_argument("--resume", default=None, metavar="DIR",
                        help="continue from the last checkpoint in DIR (usually the same as --out)")


def check_out(args) -> None:
    """A folder with a run in it is continued with --resume, never trained into anew (mixed checkpoints)."""
    from ttjax.cli import refuse_previous_run

    if args.resume is None:
        refuse_previous_run(args.out, f"--resume {args.out} continues it, or name a new folder")


def run(args) -> int:
    import json

    from ttjax import distributed, trainers

    out = distributed.process_out_dir(args.out)   # multi-host: process 0 writes the run folder
    summary = trainers.train(args.config, args.overrides, out, args.resume)
    print(json.dumps(summary, indent=2, default=float))
    print(f"outputs: {args.out} (metrics.csv, tb/, learning_curve.png, checkpoints/, summary.json)")
    return 0
