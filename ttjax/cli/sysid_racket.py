"""`ttjax sysid-racket BALL.csv JOINTS.csv --out DIR`: the paddle's normal restitution from the racket hits
of recordings of play (the ball's camera track on both sides of each hit, the paddle's motion from the joint
log through the robot's chain); writes racket.json, racket_hits.png and ball_model.json (the given
--ball-model, or the training default, with paddle_restitution replaced where identified)."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

HELP = "identify the paddle's restitution from the racket hits of a ball track (CSV) and a joint log (CSV)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("ball", help="detections CSV traj_id,t,x,y,z (s, m; t from the throw, as the joint log's)")
    parser.add_argument("joints", help="joint log CSV episode,t,cmd_<j>...,q_<j>...,qd_<j>... (episodes = traj ids)")
    parser.add_argument("--ball-model", default=None,
                        help="ball_model.json to update (ttjax sysid's); default the training default (isr)")
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--folds", type=int, default=5, help="cross-validation folds over hits")
    parser.add_argument("--seed", type=int, default=0, help="seed of the folds and the bootstrap")


def run(args) -> int:
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from ttjax.errors import InputError
    from ttjax.sysid import racket

    if args.folds < 2:
        raise InputError(f"must be >= 2, got {args.folds}", field="--folds")
    racket.check_files(args.ball, args.joints)
    progress = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    racket.identify(args.ball, args.joints, Path(args.out), ball_model=args.ball_model, folds=args.folds,
                    seed=args.seed, log=progress)
    print(f"{args.out}/ball_model.json")
    return 0
