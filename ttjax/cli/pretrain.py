"""`ttjax pretrain CONFIG --out DIR`: imitate the scripted hitter (DAgger) as a warm start for BGS.

The run folder it writes is what a rally config's `init_from:` takes; see ttjax/pretrain.py.
"""

from __future__ import annotations

HELP = "imitate the scripted hitter (DAgger) with a rally config's policy; init_from= takes the folder"


def add_arguments(parser) -> None:
    parser.add_argument("config", help="rally YAML config (its env, policy and pretrain: sections)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field, e.g. pretrain.rounds=2")
    parser.add_argument("--out", required=True, help="run folder (config.json, checkpoints/, metrics.csv, summary.json)")


def check_out(args) -> None:
    from ttjax.cli import refuse_previous_run

    refuse_previous_run(args.out)


def run(args) -> int:
    import json

    from ttjax.trainers import rally

    summary = rally.pretrain(args.config, args.overrides, args.out)
    print(json.dumps(summary, indent=2, default=float))
    print(f"outputs: {args.out} (config.json, checkpoints/, metrics.csv, learning_curve.png, summary.json); "
          f"start BGS from it with --set init_from={args.out}")
    return 0
