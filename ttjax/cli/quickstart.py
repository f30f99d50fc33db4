"""`ttjax quickstart --out DIR` (what `make run` runs): a short CPU training run of the rally task.

BGS with few directions and a short horizon (experiments/rally_quickstart.yaml) trains the
976-parameter CNN for a few minutes on 2 CPU cores and reports how the return moved.
"""

from __future__ import annotations

from pathlib import Path

HELP = "short CPU BGS training run on the rally task (the README's main job); prints where outputs went"

REPO = Path(__file__).resolve().parents[2]
DEFAULT_CONFIG = REPO / "experiments" / "rally_quickstart.yaml"


def add_arguments(parser) -> None:
    parser.add_argument("--out", required=True, help="output folder")
    parser.add_argument("--config", default=str(DEFAULT_CONFIG), help="rally config (default: %(default)s)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="override a config field, e.g. updates=10")


def _mean(rows, key):
    vals = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
    return sum(vals) / len(vals) if vals else float("nan")


def run(args) -> int:
    import sys

    from ttjax import trainers
    from ttjax.runs import RunDir

    out = Path(args.out)
    print(f"quickstart: BGS on the rally task from {args.config}; first call compiles the update "
          "(minutes on 2 CPU cores; cached in .cache/ afterwards)", file=sys.stderr)
    summary = trainers.train(args.config, args.overrides, out, None)
    rows = RunDir(out, resume=True, tensorboard=False).rows
    n = max(1, min(5, len(rows) // 3))
    first, last = _mean(rows[:n], "return_mean"), _mean(rows[-n:], "return_mean")
    ev = summary["eval"]
    print(f"return (mean over the rollouts of an update): first {n} updates {first:.3f} -> last {n} "
          f"updates {last:.3f} ({summary['updates']} updates, {summary['env_steps']} env steps, "
          f"{summary['wall_s']:.0f} s wall, {summary['device']})")
    ev0 = summary["eval_initial"]
    print(f"evaluation of the unperturbed policy on the same {ev['episodes']} throws, before -> after: "
          f"training return {ev0['mean_return']:.3f} -> {ev['mean_return']:.3f}; seed 000 C.1 sparse "
          f"reward {ev0['mean_sparse_reward']:.2f} -> {ev['mean_sparse_reward']:.2f} (hit rate "
          f"{ev0['hit_rate']:.2f} -> {ev['hit_rate']:.2f}, return rate {ev0['return_rate']:.2f} -> "
          f"{ev['return_rate']:.2f})")
    print(f"outputs in {out}/: learning_curve.png, metrics.csv, tb/ (TensorBoard), checkpoints/, "
          "summary.json, theta.npy")
    return 0
