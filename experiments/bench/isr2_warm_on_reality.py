"""A rally run folder's policy, unchanged, on an isr2 run's reality target (the last human round,
the same evaluation seed as the S2R baseline): what the i-S2R loop started from.

  python experiments/bench/isr2_warm_on_reality.py ISR2_RUN_DIR POLICY_RUN_DIR [--seed 2]
"""

import argparse
import json
import os
import time


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("isr2_run")
    ap.add_argument("policy_run")
    ap.add_argument("--seed", type=int, default=2, help="evaluation seed (isr2 uses 2 for S2R)")
    args = ap.parse_args(argv)
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
    from ttjax import config, isr2
    from ttjax import eval as ev

    t = time.perf_counter()
    path = os.path.join(args.isr2_run, "isr2_config.json")
    with open(path) as f:
        cfg = config.from_dict(isr2.ISR2Config, json.load(f), file=path)
    reality = isr2.make_reality(cfg)
    _, theta, norm, _ = ev.load_run(args.policy_run)
    rep = reality.evaluate(theta, norm, cfg.budgets.iterations - 1, args.seed, cfg.evaluation)
    rep.pop("lengths", None)
    print(json.dumps({"policy": args.policy_run, "on_reality": rep, "wall_s": time.perf_counter() - t}, default=float))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
